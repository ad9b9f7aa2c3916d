# The O2O-Afford baseline: xyz only (xyz repeated as features), stability labels, no augmentation (as
# O2O-Afford), on the developed model's scenes relabelled by stability:
# train_affordance data/variety --labels stability --config packages/pack_affordance/config/baseline.yaml --out out/train/baseline
model:
  features: xyz
train:
  epochs: 9
  budget_minutes: 60  # the training budget per model on the 2-core development machine
  batch_scenes: 8
  lr: 0.001
  lr_decay: 0.85
  class_balance: sqrt
  seed: 0
  augment:
    enabled: false
