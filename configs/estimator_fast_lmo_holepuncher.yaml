# The "fast" estimator (issue 16's eight LM-O objects; shipped as checkpoints/estimator-lmo-holepuncher.pt, 6000 steps as the other seven, 8395 s fp32 on a 2-core CPU over three sessions, 1.2-1.6 s a step; the earlier 3000-step model is in docs/results/real-frames.md) for the real LM-O holepuncher mesh (obj_id 12), rendered in its scanned colours,
# trained on crops around the object (estimator.roi) from cameras aimed anywhere, 0.3-1.3 m away.
#
# Data (rendered once, ~5 min at 320x240; envs.viewpoints draws the cameras):
#   .venv/bin/python scripts/render_dataset.py --out data/lmo-holepuncher-wild --object lmo:12 --split train --scenes 600 --views 10 --env-move-prob 0.25 --lookalikes 1 --min-visib 0.05
#   .venv/bin/python scripts/render_dataset.py --out data/lmo-holepuncher-wild --object lmo:12 --split train_occluded --occluded --seed 500000 --scenes 200 --views 10 --env-move-prob 0.25 --lookalikes 1
#   .venv/bin/python scripts/render_dataset.py --out data/lmo-holepuncher-wild --object lmo:12 --split val --seed 700000 --scenes 20 --views 10 --env-move-prob 0
# Train (resumable; a killed run loses at most ckpt_every steps):
#   .venv/bin/python scripts/train_estimator.py --config configs/estimator_fast_lmo_holepuncher.yaml [--resume]
# Batch 4, 1 torch thread: ~0.45-0.55 s per step with bf16 on a CPU's AMX units (6000 steps in
# 45-60 minutes on one core); 0.8-1.4 s in fp32 on a 2-core CPU without them (the shipped runs'
# wall times: checkpoints/manifest.json).
data: [data/lmo-holepuncher-wild/train, data/lmo-holepuncher-wild/train_occluded]
val_data: [data/lmo-holepuncher-wild/val]
val_scenes: 0
val_max_pairs: 180      # 20 held-out scenes x 9 pairs (32 pairs picked bad checkpoints, issue 19)
models_dir: ""          # data/lmo-holepuncher-wild/models
obj_id: 12
preset: fast
# the fast preset (coarse 16^3 at 3 cm, fine 16^3 over 1.5 d); prior_depth = the training pairs'
# mean object depth and size_depth_factor (initial depth from the mask's size) are calibrated
# on the training data.
estimator: {coarse_shape: [16, 16, 16], coarse_spacing: 0.03}
steps: 6000
batch_size: 4
lr: 0.001
weight_decay: 0.0001
warmup_steps: 100
min_lr_ratio: 0.05
grad_clip: 5.0
roi: true               # crops around the object, the initial centre drawn as at test time
roi_shift: 0.15
roi_depth_scale: [0.8, 1.25]
val_every: 500
ckpt_every: 100
log_every: 10
out_dir: runs/estimator-wild-lmo-holepuncher
seed: 0
num_workers: 1
augment: true
skip_bad: false
threads: 1
device: auto
precision: auto         # bf16 where the CPU/GPU has bf16 units
progress: true
