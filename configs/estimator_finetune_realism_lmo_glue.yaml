# Realism fine-tuning (issue 16; opt-in, not shipped) of the shipped LM-O glue model (obj_id 11):
# 3000 steps on its plain and realism renders mixed (configs/base/estimator_finetune_realism_lmo.yaml).
#
# Data (rendered once, resumable scene by scene; ~3 min plain, ~8 min realism on a 2-core CPU):
#   .venv/bin/python scripts/render_wild.py --object lmo:11 --out data/lmo-glue-wild --splits train train_occluded val
#   .venv/bin/python scripts/render_wild.py --object lmo:11 --out data/lmo-glue-wild-realism --splits train train_occluded val --scene-config configs/scene_realism.yaml
# Train (resumable; ~25 min in bf16 on a CPU with bf16 units):
#   .venv/bin/python scripts/train_estimator.py --config configs/estimator_finetune_realism_lmo_glue.yaml [--resume]
base: base/estimator_finetune_realism_lmo.yaml    # the recipe's every other setting
data: [data/lmo-glue-wild/train, data/lmo-glue-wild/train_occluded, data/lmo-glue-wild-realism/train, data/lmo-glue-wild-realism/train_occluded]
val_data: [data/lmo-glue-wild/val, data/lmo-glue-wild-realism/val]
obj_id: 11
init_from: checkpoints/estimator-lmo-glue.pt
out_dir: runs/estimator-ft-mix-lmo-glue
