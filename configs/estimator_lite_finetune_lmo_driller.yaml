# Plain + realism fine-tuning (issue 16; opt-in, not shipped) of the LM-O driller's Lite0 realism candidate
# (obj_id 8): 2000 steps on its plain and realism renders mixed (configs/base/estimator_lite_finetune_lmo.yaml).
#
# Data as configs/estimator_finetune_realism_lmo_driller.yaml says; train (resumable; ~16 min in bf16):
#   .venv/bin/python scripts/train_estimator.py --config configs/estimator_lite_finetune_lmo_driller.yaml [--resume]
base: base/estimator_lite_finetune_lmo.yaml    # the recipe's every other setting
data: [data/lmo-driller-wild/train, data/lmo-driller-wild/train_occluded, data/lmo-driller-wild-realism/train, data/lmo-driller-wild-realism/train_occluded]
val_data: [data/lmo-driller-wild/val, data/lmo-driller-wild-realism/val]
obj_id: 8
init_from: checkpoints/candidates/estimator-realism-lmo-driller.pt
out_dir: runs/estimator-lite-ft-mix-lmo-driller
