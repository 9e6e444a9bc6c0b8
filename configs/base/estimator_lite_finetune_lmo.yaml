# Plain + realism fine-tuning of the Lite0 realism candidates (issue 16; opt-in, not shipped), shared by
# configs/estimator_lite_finetune_lmo_<object>.yaml, which add only their data, object, starting model
# and run folder (`base:`, estimator.training.config): a realism candidate
# (checkpoints/candidates/estimator-realism-lmo-<object>.pt: EfficientNet-Lite0's first stages frozen,
# 3000 + 3000 steps on the realism renders) trained 2000 more steps on its plain renders and its realism
# renders mixed half and half, so that it keeps the ImageNet front that finds the real objects and
# regains what the realism renders cost it on the plain renders (4.0-7.3 points at localisation scale 2,
# docs/results/real-frames.md); checkpoints chosen on both validation splits. Not a run by itself.
base: estimator_realism_lmo.yaml   # the realism recipe: Lite0, sensor augmentation, RoI crops, ...
steps: 2000
warmup_steps: 50        # a short re-warm-up: the weights are trained already
