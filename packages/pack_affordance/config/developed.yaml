# The developed model (thesis 2.4): xyz + rgb on the semantic dataset, with camera augmentation.
# train_affordance data/semantic --config packages/pack_affordance/config/developed.yaml --out out/train/developed
model:
  features: xyzrgb
train:
  epochs: 19
  batch_scenes: 8
  lr: 0.001
  lr_decay: 0.85
  class_balance: sqrt
  seed: 0
  augment:
    enabled: true
