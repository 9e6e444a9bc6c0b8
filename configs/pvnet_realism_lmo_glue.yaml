# PVNet on the realism recipe's renders for the LM-O glue (obj_id 11; issue 16, opt-in, not shipped): the
# paper's monocular and late-fusion baselines for configs/estimator_realism_lmo_glue.yaml, trained as
# configs/pvnet_fast_lmo_glue.yaml (PVNet's loss only: segmentation BCE + vector-field smooth-L1,
# and the localisation's BCE) on the same realism renders, with the same frozen EfficientNet-Lite0
# front, sensor augmentation and 3000 steps as the two-view model. Measured in docs/results/real-frames.md
# ("The paper's baselines as PVNets trained on the realism renders").
# Data: as in configs/estimator_realism_lmo_glue.yaml. Train (resumable; ~1.4 s a step alone on a 2-core
# CPU, ~1.8 s two at once):
#   .venv/bin/python scripts/train_estimator.py --config configs/pvnet_realism_lmo_glue.yaml [--resume]
# Evaluate the baselines on the real pairs beside ours:
#   .venv/bin/python scripts/evaluate_estimator.py --checkpoint runs/estimator-lite-realism-lmo-glue/estimator.pt --pvnet runs/pvnet-lite-realism-lmo-glue/estimator.pt --data ../shared/data/lmo/real_dev --localisation two-view --methods monocular late_fusion_svd late_fusion_soft_ransac ours
base: base/pvnet_realism_lmo.yaml    # the recipe's every other setting
data: [data/lmo-glue-wild-realism/train, data/lmo-glue-wild-realism/train_occluded]
val_data: [data/lmo-glue-wild-realism/val]     # its own realism split
obj_id: 11
out_dir: runs/pvnet-lite-realism-lmo-glue
