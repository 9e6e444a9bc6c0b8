# Realism fine-tuning (issue 16; opt-in, not shipped), shared by
# configs/estimator_finetune_realism_lmo_<object>.yaml, which add only their data, object, starting
# model and run folder (`base:`, estimator.training.config): the shipped model of the object
# (checkpoints/estimator-lmo-<object>.pt, the fast preset's ResNet features, trained 6000 steps on the
# plain renders) trained 3000 more steps on its plain renders and the realism renders
# (configs/scene_realism.yaml) mixed half and half, with the `sensor` augmentation; checkpoints chosen
# on both validation splits (val_max_pairs 180: ~90 pairs of each). Plain renders in the mix keep what
# the shipped model does on them (the realism renders alone cost 11 points on the can's plain renders
# in 1500 steps, docs/results/real-frames.md). Not a run by itself (no data, no object).
base: estimator_realism_lmo.yaml   # the realism recipe's every setting but these two
estimator: {feature_encoder: resnet}   # the shipped models' own encoder, not Lite0
warmup_steps: 50        # a short re-warm-up: the weights are trained already
