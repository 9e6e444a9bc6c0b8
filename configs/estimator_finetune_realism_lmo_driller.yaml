# Realism fine-tuning (issue 16; opt-in, not shipped) of the shipped LM-O driller model (obj_id 8):
# 3000 steps on its plain and realism renders mixed (configs/base/estimator_finetune_realism_lmo.yaml).
#
# Data (rendered once, resumable scene by scene; ~3 min plain, ~8 min realism on a 2-core CPU):
#   .venv/bin/python scripts/render_wild.py --object lmo:8 --out data/lmo-driller-wild --splits train train_occluded val
#   .venv/bin/python scripts/render_wild.py --object lmo:8 --out data/lmo-driller-wild-realism --splits train train_occluded val --scene-config configs/scene_realism.yaml
# Train (resumable; ~25 min in bf16 on a CPU with bf16 units):
#   .venv/bin/python scripts/train_estimator.py --config configs/estimator_finetune_realism_lmo_driller.yaml [--resume]
base: base/estimator_finetune_realism_lmo.yaml    # the recipe's every other setting
data: [data/lmo-driller-wild/train, data/lmo-driller-wild/train_occluded, data/lmo-driller-wild-realism/train, data/lmo-driller-wild-realism/train_occluded]
val_data: [data/lmo-driller-wild/val, data/lmo-driller-wild-realism/val]
obj_id: 8
init_from: checkpoints/estimator-lmo-driller.pt
out_dir: runs/estimator-ft-mix-lmo-driller
