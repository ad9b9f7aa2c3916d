# The developed model (thesis 2.4): xyz + rgb on the variety datasets' semantic labels, with camera
# augmentation and auxiliary semantic heads (pack_affordance.network.semantic_aux): besides the trials'
# placement loss, the scene features learn each sampled point's class (box, hard, soft) and its
# distance to the nearest hard and soft item, and the item's global feature its labels (hard,
# stackable): the quantities the rule decides by, learned from geometry on variety data. The heads
# are for training only; the shipped network scores placements exactly as one without them.
# Without them (semantic_aux: false) it is the plain model of the README's history table.
# train_affordance data/variety data/variety_r3 --config packages/pack_affordance/config/developed.yaml --out out/train/developed
model:
  features: xyzrgb
  semantic_aux: true
train:
  epochs: 9
  budget_minutes: 60  # the training budget per model on the 2-core development machine
  batch_scenes: 8
  lr: 0.001
  lr_decay: 0.85
  class_balance: sqrt
  seed: 0
  semantic_weight: 1.0
  augment:
    enabled: true
