# The realism recipe (issue 16; opt-in, not shipped), shared by configs/estimator_realism_lmo_<object>.yaml,
# which add only their data, object and run folder (`base:`, estimator.training.config):
# EfficientNet-Lite0's first stages frozen (ImageNet weights, estimator.backbones), trained 3000 steps
# on renders with every scene setting of configs/scene_realism.yaml and the `sensor` augmentation.
# Measured on all eight objects in docs/results/real-frames.md ("All eight on the realism recipe").
# Not a run by itself (no data, no object).
val_scenes: 0
val_max_pairs: 180      # 20 held-out scenes x 9 pairs (32 pairs picked bad checkpoints, issue 19)
models_dir: ""          # <data[0]>/../models, the renders' own copy of the meshes
preset: fast
# the fast preset (coarse 16^3 at 3 cm, fine 16^3 over 1.5 d); prior_depth = the training pairs'
# mean object depth and size_depth_factor (initial depth from the mask's size) are calibrated
# on the training data.
estimator: {coarse_shape: [16, 16, 16], coarse_spacing: 0.03, feature_encoder: efficientnet_lite0}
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
