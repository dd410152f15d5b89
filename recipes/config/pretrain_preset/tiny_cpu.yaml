# @package _global_
# CPU default: the tiny network on half-resolution tabletop images (320x160 -> 160x80, 10x5 patches).
# Its shape is the CPU backbone, config/backbone/tiny_cpu.yaml (read here as `model`), which the
# fine-tuning default reads too.
defaults:
  - /backbone@model: tiny_cpu
  - _self_
pretrain:
  preset: ${model.preset}
  image_size: ${model.image_size}
  model_overrides: ${model.overrides}
  batch_size: 16
  base_lr: 1.6e-2     # lr = 1.6e-2 * 16 / 256 = 1e-3
  warmup_steps: 50
  steps: 3000
  amp: fp32           # tiny matmuls gain nothing from bf16 on CPU (benchmarks/pretrain_throughput.py)
  eval_every: 200
  viz_every: 200
  save_every: 200
