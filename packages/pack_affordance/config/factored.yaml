# The developed model with a factored score (pack_affordance.network.model.ModelConfig.factored): a
# stability logit learned from every trial's simulated outcome and a plausibility logit learned from
# the trials that stayed put and from the rule at 32 more points of each scene per batch
# (pack_affordance.training.rule_targets); the placement score is the product of the two probabilities.
# train_affordance data/variety --config packages/pack_affordance/config/factored.yaml --out out/train/factored
model:
  features: xyzrgb
  factored: true
train:
  epochs: 9
  batch_scenes: 8
  lr: 0.001
  lr_decay: 0.85
  class_balance: sqrt
  seed: 0
  rule_points: 32
  augment:
    enabled: true
