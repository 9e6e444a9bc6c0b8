# The shipped "fast" estimator for the built-in mug (obj_id 8 = 1 + index in
# builtin_object_names()), trained on this 2-core CPU machine in about 2 hours.
#
# Data (rendered once, ~1 min):
#   .venv/bin/python scripts/render_dataset.py --out data/mug --object mug --split train --scenes 500 --views 10 --width 160 --height 120
#   .venv/bin/python scripts/render_dataset.py --out data/mug --object mug --split train_occluded --occluded --seed 500000 --scenes 150 --views 10 --width 160 --height 120
# Train (resumable; a killed run loses at most ckpt_every steps):
#   .venv/bin/python scripts/train_estimator.py --config configs/estimator_fast.yaml [--resume]
# Measured step time (batch 4, 1 torch thread with OMP_WAIT_POLICY=PASSIVE): ~0.55 s per step on
# an otherwise idle core (2 threads are 4-10x SLOWER on this shared 2-core machine: OpenMP
# spin-waits), so 4000 steps take about 40-60 minutes.
data: [data/mug/train, data/mug/train_occluded]
val_data: []            # hold out the last val_scenes scenes of data
val_scenes: 4
val_max_pairs: 32
models_dir: ""          # data/mug/models
obj_id: 8
preset: fast
# the fast preset (coarse 16^3 at 3 cm, fine 16^3 over 1.5 d); these are its grid fields,
# spelled out; prior_depth = the training pairs' mean object depth.
estimator: {coarse_shape: [16, 16, 16], coarse_spacing: 0.03}
steps: 4000
batch_size: 4
lr: 0.001
weight_decay: 0.0001
warmup_steps: 100
min_lr_ratio: 0.05
grad_clip: 5.0
center_jitter_m: 0.03
val_every: 200
ckpt_every: 100
log_every: 10
out_dir: runs/estimator-fast-mug-4k
seed: 0
num_workers: 1
augment: true
skip_bad: false
threads: 1
device: auto
precision: fp32        # the shipped model was trained in fp32; "auto" = bf16 where supported
progress: true
