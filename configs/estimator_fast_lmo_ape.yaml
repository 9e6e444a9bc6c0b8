# The fast estimator for the real LM-O ape mesh (obj_id 1), rendered in its scanned colours:
#   python scripts/render_dataset.py --out data/lmo-ape --object lmo:1 --split train --scenes 400 --views 10 --width 160 --height 120
#   python scripts/render_dataset.py --out data/lmo-ape --object lmo:1 --split train_occluded --occluded --seed 500000 --scenes 100 --views 10 --width 160 --height 120
#   python scripts/train_estimator.py --config configs/estimator_fast_lmo_ape.yaml
# 2500 steps (batch 4, 1 thread): ~25-40 minutes on one core of the 2-core CPU.
data: [data/lmo-ape/train, data/lmo-ape/train_occluded]
val_data: []            # hold out the last val_scenes scenes of data
val_scenes: 4
val_max_pairs: 32
models_dir: ""          # data/mug/models
obj_id: 1
preset: fast
# the fast preset (coarse 16^3 at 3 cm, fine 16^3 over 1.5 d); these are its grid fields,
# spelled out; prior_depth = the training pairs' mean object depth.
estimator: {coarse_shape: [16, 16, 16], coarse_spacing: 0.03}
steps: 2500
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
out_dir: runs/estimator-fast-lmo-ape
seed: 0
num_workers: 1
augment: true
skip_bad: false
threads: 1
device: auto
precision: fp32        # the shipped model was trained in fp32; "auto" = bf16 where supported
progress: true
