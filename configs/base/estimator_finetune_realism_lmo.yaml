# Realism fine-tuning (issue 16; opt-in, not shipped), shared by
# configs/estimator_finetune_realism_lmo_<object>.yaml, which add only their data, object, starting
# model and run folder (`base:`, estimator.training.config): the shipped model of the object
# (checkpoints/estimator-lmo-<object>.pt, the fast preset's ResNet features, trained 6000 steps on the
# plain renders) trained 3000 more steps on its plain renders and the realism renders
# (configs/scene_realism.yaml) mixed half and half, with the `sensor` augmentation; checkpoints chosen
# on both validation splits. Plain renders in the mix keep what the shipped model does on them (the
# realism renders alone cost 11 points on the can's plain renders in 1500 steps,
# docs/results/real-frames.md). Not a run by itself (no data, no object).
val_scenes: 0
val_max_pairs: 180      # 20 + 20 held-out scenes, ~90 pairs of each
models_dir: ""          # <data[0]>/../models, the renders' own copy of the meshes
preset: fast
estimator: {coarse_shape: [16, 16, 16], coarse_spacing: 0.03}   # the shipped models' own
steps: 3000
batch_size: 4
lr: 0.001
weight_decay: 0.0001
warmup_steps: 50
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
