# Realism fine-tuning (issue 16; opt-in, not shipped) of the shipped LM-O ape model (obj_id 1):
# 3000 steps on its plain and realism renders mixed (configs/base/estimator_finetune_realism_lmo.yaml).
#
# Data (rendered once, resumable scene by scene; ~3 min plain, ~8 min realism on a 2-core CPU):
#   .venv/bin/python scripts/render_wild.py --object lmo:1 --out data/lmo-ape-wild --splits train train_occluded val
#   .venv/bin/python scripts/render_wild.py --object lmo:1 --out data/lmo-ape-wild-realism --splits train train_occluded val --scene-config configs/scene_realism.yaml
# Train (resumable; ~25 min in bf16 on a CPU with bf16 units):
#   .venv/bin/python scripts/train_estimator.py --config configs/estimator_finetune_realism_lmo_ape.yaml [--resume]
base: base/estimator_finetune_realism_lmo.yaml    # the recipe's every other setting
data: [data/lmo-ape-wild/train, data/lmo-ape-wild/train_occluded, data/lmo-ape-wild-realism/train, data/lmo-ape-wild-realism/train_occluded]
val_data: [data/lmo-ape-wild/val, data/lmo-ape-wild-realism/val]
obj_id: 1
init_from: checkpoints/estimator-lmo-ape.pt
out_dir: runs/estimator-ft-mix-lmo-ape
