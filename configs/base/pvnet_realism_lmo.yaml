# PVNet on the realism recipe's renders (issue 16; opt-in, not shipped), shared by
# configs/pvnet_realism_lmo_<object>.yaml, which add only their data, object and run folder: the paper's
# monocular and late-fusion baselines for configs/estimator_realism_lmo_<object>.yaml, trained as
# configs/pvnet_fast_lmo_<object>.yaml (PVNet's loss only: segmentation BCE + vector-field smooth-L1, and
# the localisation's BCE) on the same realism renders, with the same frozen EfficientNet-Lite0 front,
# sensor augmentation and 3000 steps as the two-view model. Not a run by itself (no data, no object).
val_scenes: 0
val_max_pairs: 180      # 20 held-out scenes x 9 pairs (32 pairs picked bad checkpoints, issue 19)
models_dir: ""          # <data[0]>/../models, the renders' own copy of the meshes
preset: fast
estimator: {objective: pvnet, full_channels: 32, quarter_channels: 32, feature_encoder: efficientnet_lite0}
steps: 3000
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
seed: 0
num_workers: 0
augment: true
augment_config: {channel_gain: 0.15, gamma: 0.2, motion_blur_prob: 0.2, jpeg_prob: 0.3}  # the sensor row
skip_bad: false
threads: 1
device: auto
precision: auto         # bf16 where the CPU/GPU has bf16 units
progress: true
