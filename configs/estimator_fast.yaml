# The shipped "fast" estimator for the built-in mug (obj_id 8 = 1 + index in
# builtin_object_names()), trained on this 2-core CPU machine in about 2 hours.
#
# Data (rendered once, ~1 min):
#   .venv/bin/python scripts/render_dataset.py --out data/mug --object mug --split train --scenes 500 --views 10 --width 160 --height 120
#   .venv/bin/python scripts/render_dataset.py --out data/mug --object mug --split train_occluded --occluded --seed 500000 --scenes 150 --views 10 --width 160 --height 120
# Train (resumable; a killed run loses at most ckpt_every steps):
#   .venv/bin/python scripts/train_estimator.py --config configs/estimator_fast.yaml [--resume]
# Measured step time (batch 4, fast preset, 2 threads): CPU time ~3.8 s per step, i.e. about
# 2-2.5 s wall on an idle 2-core machine (3.9-6.5 s when other jobs share it):
# 2400 steps ~ 1.5-1.7 h idle. Shorten with `steps=...` on the command line if the machine is busy.
data: [data/mug/train, data/mug/train_occluded]
val_data: []            # hold out the last val_scenes scenes of data
val_scenes: 4
val_max_pairs: 32
models_dir: ""          # data/mug/models
obj_id: 8
preset: fast
# coarse grid 16^3 at 3 cm (a 0.48 m cube) instead of the preset's 24^3 at 2.5 cm: 3.4x fewer
# coarse cells, which makes a CPU training step affordable; prior_depth = the training pairs'
# mean object depth.
estimator: {coarse_shape: [16, 16, 16], coarse_spacing: 0.03}
steps: 1500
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
out_dir: runs/estimator-fast-mug
seed: 0
num_workers: 1
augment: true
skip_bad: false
threads: 2
device: auto
progress: true
