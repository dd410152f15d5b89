# @package _global_
# The paper's network (ViT-B/16, 6 + 6 blocks, decoder 8 x 512) at 224x224; meant for GPUs.
pretrain:
  preset: b16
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
