# The N-view estimator for the built-in mug (issue 18): one volume over the reference and
# K >= 1 query views (estimator.query_fusion: mean_var, volume.build_fused_volume), trained with
# K drawn from 1-3 (extra_queries: 2 more views of the pair's scene, 0-2 per pair), warm-started
# from the shipped two-view mug model (init_from: its head's weights in the first input channels,
# zeros on the variance channels, so step 0 is the two-view model at K = 1).
# Data: configs/estimator_fast.yaml (data/mug-wild). Train (resumable):
#   .venv/bin/python scripts/train_estimator.py --config configs/estimator_nview_mug.yaml [--resume]
# Validation picks the checkpoint on two-view pairs (K = 1), the accuracy K = 1 must keep.
data: [data/mug-wild/train, data/mug-wild/train_occluded]
val_data: [data/mug-wild/val]
val_scenes: 0
val_max_pairs: 180
models_dir: ""
obj_id: 8
preset: fast
# the source model's config (checkpoints/estimator-mug.pt), fusing any number of query views
estimator:
  coarse_shape: [16, 16, 16]
  coarse_spacing: 0.03
  prior_depth: 0.8364
  size_depth_factor: 0.971
  query_fusion: mean_var
extra_queries: 2
init_from: checkpoints/estimator-mug.pt
steps: 3000
batch_size: 4
lr: 0.0003              # a fine-tune: a third of the from-scratch rate
weight_decay: 0.0001
warmup_steps: 100
min_lr_ratio: 0.05
grad_clip: 5.0
roi: true
roi_shift: 0.15
roi_depth_scale: [0.8, 1.25]
val_every: 500
ckpt_every: 100
log_every: 10
out_dir: runs/estimator-nview-mug
seed: 0
num_workers: 1
augment: true
skip_bad: false
threads: 1
device: auto
precision: auto
progress: true
