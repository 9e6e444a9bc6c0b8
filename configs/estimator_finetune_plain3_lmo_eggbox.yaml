# Realism fine-tuning of the shipped LM-O eggbox model (obj_id 10) with three plain renders to one
# realism render (issue 16; shipped as checkpoints/estimator-real-lmo-eggbox.pt, the eggbox's model
# for real frames, chosen over the realism model on the plain validation renders): half and half
# (configs/estimator_finetune_realism_lmo_eggbox.yaml) cost the eggbox 6.6 [2.9, 10.3] points on
# its plain held-out renders, past the 5 the issue allows; listing the plain training splits three
# times draws three plain pairs to each realism pair. Every other setting as the fine-tuning recipe
# (configs/base/estimator_finetune_realism_lmo.yaml), validation on both renders' val splits.
#
# Data as configs/estimator_finetune_realism_lmo_eggbox.yaml says; train (resumable; ~25 min in bf16):
#   .venv/bin/python scripts/train_estimator.py --config configs/estimator_finetune_plain3_lmo_eggbox.yaml [--resume]
base: base/estimator_finetune_realism_lmo.yaml    # the recipe's every other setting
data: [data/lmo-eggbox-wild/train, data/lmo-eggbox-wild/train_occluded,
       data/lmo-eggbox-wild/train, data/lmo-eggbox-wild/train_occluded,
       data/lmo-eggbox-wild/train, data/lmo-eggbox-wild/train_occluded,
       data/lmo-eggbox-wild-realism/train, data/lmo-eggbox-wild-realism/train_occluded]
val_data: [data/lmo-eggbox-wild/val, data/lmo-eggbox-wild-realism/val]
obj_id: 10
init_from: checkpoints/estimator-lmo-eggbox.pt
out_dir: runs/estimator-ft-plain3-lmo-eggbox
