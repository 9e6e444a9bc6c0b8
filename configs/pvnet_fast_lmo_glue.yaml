# PVNet as its own model for the LM-O glue mesh (issue 16's eight objects; shipped as checkpoints/pvnet-lmo-glue.pt, 3000 steps as the glue estimator's, 3402 s fp32; the vector-field targets as rendered, which beat the canonical twin on the held-out renders, README): the same feature network, data, RoI crops,
# augmentation, schedule and loop as the two-view estimator, trained on PVNet's loss only
# (segmentation BCE + vector-field smooth-L1 on both crops, and the localisation's BCE);
# validated by voting + EPnP on the reference crops. The monocular and late-fusion baselines
# run on it: scripts/evaluate_estimator.py --checkpoint <ours> --pvnet <this run's estimator.pt>.
# Data: as in configs/estimator_fast_lmo_ape.yaml. Train (resumable):
#   .venv/bin/python scripts/train_estimator.py --config configs/pvnet_fast_lmo_ape.yaml [--resume]
# batch 4: 0.61 s per step on a 2-core CPU without bf16 units (fp32, 2 threads; the two-view model 0.56 s).
data: [data/lmo-glue-wild/train, data/lmo-glue-wild/train_occluded]
val_data: [data/lmo-glue-wild/val]
val_scenes: 0
val_max_pairs: 180      # 20 held-out scenes x 9 pairs (32 pairs picked bad checkpoints, issue 19)
models_dir: ""          # data/lmo-glue-wild/models
obj_id: 11
preset: fast
# the fast preset (coarse 16^3 at 3 cm, fine 16^3 over 1.5 d); prior_depth = the training pairs'
# mean object depth and size_depth_factor (initial depth from the mask's size) are calibrated
# on the training data.
estimator: {objective: pvnet, full_channels: 32, quarter_channels: 32}   # as rendered: beat `view_keypoint_symmetry: canonical` on the held-out renders (docs/results/real-frames.md)
# the feature net alone (PVNet's own loss, no 3D heads) with PVNet's 32 channels in the
# decoder's last layers: with the fast preset's 16 the 18 vector-field channels come from 16
# features (a 16-channel run voted keypoints 10-30 px off and scored 0 % on val after 3000 steps).
# The glue is symmetric, so each view's vector-field targets follow one twin, the canonical one
# (losses.canonical_pose): as rendered, the eggbox's PVNet voted a blend of the twins (monocular
# depth 2.14x, 0 % ADD-S); canonical came nearer on the eggbox's val (mean ADD-S 0.26/0.36 m vs
# 1.29/0.96 m at 500/1000 steps)
steps: 3000             # the shipped model's (the other six: 6000); the two-view model's steps and batch, at 1.09x its step cost (fp32, 2 threads: 0.61 vs 0.56 s)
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
out_dir: runs/pvnet-wild-lmo-glue-3k-as-rendered
seed: 0
num_workers: 1
augment: true
skip_bad: false
threads: 1
device: auto
precision: auto         # bf16 where the CPU/GPU has bf16 units
progress: true
