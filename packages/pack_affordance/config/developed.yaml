# The developed model (thesis 2.4): xyz + rgb on the variety dataset's semantic labels, with camera
# augmentation. train_affordance data/variety --config packages/pack_affordance/config/developed.yaml --out out/train/developed
model:
  features: xyzrgb
train:
  epochs: 9
  batch_scenes: 8
  lr: 0.001
  lr_decay: 0.85
  class_balance: sqrt
  seed: 0
  augment:
    enabled: true
