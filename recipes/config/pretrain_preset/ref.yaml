# @package _global_
# The reference implementation's registered model (decoder 4 x 512, 8 heads) at 224x224.
pretrain:
  preset: ref
  image_size: [224, 224]
  model_overrides: {}
  batch_size: 64
  base_lr: 1.5e-4
  warmup_steps: 2000
  steps: 100000
  amp: auto
  eval_every: 2000
  viz_every: 2000
  save_every: 2000
