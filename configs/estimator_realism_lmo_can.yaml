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
base: base/estimator_realism_lmo.yaml    # the recipe's every other setting
data: [data/lmo-can-wild-realism/train, data/lmo-can-wild-realism/train_occluded]
val_data: [data/lmo-can-wild-realism/val]     # its own realism split
obj_id: 5
out_dir: runs/estimator-lite-realism-lmo-can
