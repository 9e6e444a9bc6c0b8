# The realism recipe (issue 16; opt-in, not shipped) for the LM-O can (obj_id 5): EfficientNet-Lite0's
# first stages frozen (ImageNet weights, estimator.backbones), trained 3000 steps on renders with every
# scene setting of configs/scene_realism.yaml and the `sensor` augmentation. Measured on all eight objects in
# docs/results/real-frames.md ("The realism recipe on three objects", "Five objects on the realism
# recipe", "The driller, the sixth on the recipe", "All eight on the realism recipe").
#
# Data (rendered once, ~8 min on a 2-core CPU; resumable scene by scene):
#   .venv/bin/python scripts/render_wild.py --object lmo:5 --out data/lmo-can-wild-realism --splits train train_occluded val --scene-config configs/scene_realism.yaml
# Train (resumable; ~1 h fp32 on a 2-core CPU, 1.1-1.8 s a step):
#   .venv/bin/python scripts/train_estimator.py --config configs/estimator_realism_lmo_can.yaml [--resume]
# Evaluate on the real pairs as measured (two-view localisation, five depth hypotheses):
#   .venv/bin/python scripts/evaluate_estimator.py --checkpoint runs/estimator-lite-realism-lmo-can/estimator.pt --data ../shared/data/lmo/real_dev --localisation two-view --depth-hypotheses 0.5 0.7 1.0 1.4 2.0 --methods ours
data: [data/lmo-can-wild-realism/train, data/lmo-can-wild-realism/train_occluded]
val_data: [data/lmo-can-wild-realism/val]     # its own realism split
val_scenes: 0
val_max_pairs: 180      # 20 held-out scenes x 9 pairs (32 pairs picked bad checkpoints, issue 19)
models_dir: ""          # data/lmo-can-wild-realism/models
obj_id: 5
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
out_dir: runs/estimator-lite-realism-lmo-can
seed: 0
num_workers: 0
augment: true
augment_config: {channel_gain: 0.15, gamma: 0.2, motion_blur_prob: 0.2, jpeg_prob: 0.3}  # the sensor row
skip_bad: false
threads: 1
device: auto
precision: auto         # bf16 where the CPU/GPU has bf16 units
progress: true
