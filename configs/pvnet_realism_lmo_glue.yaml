# PVNet on the realism recipe's renders for the LM-O glue (obj_id 11; issue 16, opt-in, not shipped): the
# paper's monocular and late-fusion baselines for configs/estimator_realism_lmo_glue.yaml, trained as
# configs/pvnet_fast_lmo_glue.yaml (PVNet's loss only: segmentation BCE + vector-field smooth-L1,
# and the localisation's BCE) on the same realism renders, with the same frozen EfficientNet-Lite0
# front, sensor augmentation and 3000 steps as the two-view model. Not measured yet.
# Data: as in configs/estimator_realism_lmo_glue.yaml. Train (resumable; ~1.4 s a step alone on a 2-core
# CPU, ~1.8 s two at once):
#   .venv/bin/python scripts/train_estimator.py --config configs/pvnet_realism_lmo_glue.yaml [--resume]
# Evaluate the baselines on the real pairs beside ours:
#   .venv/bin/python scripts/evaluate_estimator.py --checkpoint runs/estimator-lite-realism-lmo-glue/estimator.pt --pvnet runs/pvnet-lite-realism-lmo-glue/estimator.pt --data ../shared/data/lmo/real_dev --localisation two-view --methods monocular late_fusion_svd late_fusion_soft_ransac ours
data: [data/lmo-glue-wild-realism/train, data/lmo-glue-wild-realism/train_occluded]
val_data: [data/lmo-glue-wild-realism/val]     # its own realism split
val_scenes: 0
val_max_pairs: 180      # 20 held-out scenes x 9 pairs (32 pairs picked bad checkpoints, issue 19)
models_dir: ""          # data/lmo-glue-wild-realism/models
obj_id: 11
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
out_dir: runs/pvnet-lite-realism-lmo-glue
seed: 0
num_workers: 0
augment: true
augment_config: {channel_gain: 0.15, gamma: 0.2, motion_blur_prob: 0.2, jpeg_prob: 0.3}  # the sensor row
skip_bad: false
threads: 1
device: auto
precision: auto         # bf16 where the CPU/GPU has bf16 units
progress: true
