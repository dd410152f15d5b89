# Affordance fine-tuning on tabletop tasks + CLIPort-protocol evaluation (paper Tables 1 and 2).
#   python recipes/finetune_tabletop.py                       # put-block-in-bowl from scratch, small
#   python recipes/finetune_tabletop.py init=runs/pretrain/model tasks='[put-block-in-bowl,packing-boxes-pairs]'
#   python recipes/finetune_tabletop.py train.place_head=transport  # CLIPort's transport instead of the expanded map
defaults:
  - backbone@model: tiny_cpu  # scratch backbone (model.preset, model.image_size, model.overrides): the CPU pretraining shape
  - finetune@train: base      # the schema of `train` (FinetuneConfig, lavaman_rl.train.configs)
  - _self_
method: lavaman              # column name in the tables
tasks: [put-block-in-bowl]
mode: seen                   # task variant (colours / objects): seen | unseen | full
n_demos: 20                  # training episodes per task (train seeds 0, 2, 4, ...)
demos_root: null             # <root>/<task>/ DemoStores; null: ${out}/demos (missing ones are collected with the oracle)
init: null                   # pretraining checkpoint dir (save_lavaman: config.json + model.safetensors); null = no pre-training
model:                       # scratch backbone when init is null; the backbone sees the 320x160 map resized to model.image_size
  text_encoder: minilm
train:
  steps: 300
  batch_size: 8
  lr: 5.0e-4                 # head
  backbone_lr: 1.0e-4
  weight_decay: 1.0e-4
  warmup_steps: 30
  grad_clip: 1.0
  augment: true
  max_angle: 3.141592653589793
  max_shift: 0.1
  freeze_backbone: false
  amp: auto                   # bf16 on AVX512-BF16 / AMX CPUs, else fp32 (bf16 is emulated there: 11x slower)
  save_every: 100
  keep_last: 0
  log_every: 10
  seed: 0
  place_head: expanded       # expanded (the paper's 36-channel map) | transport (CLIPort's rotated-crop correlation)
  goal_loss: 0.0              # > 0: add the pretext loss on (observation, next observation) with this weight
  freeze_goal: false          # keep the backbone's decoder and goal-image head frozen
eval:
  n_val: 3                   # val seeds per task per checkpoint (CLIPort: checkpoint chosen on val)
  n_test: 10                 # test seeds per task (paper: 100)
  select_on_val: true
  rerun: true                # ${out}/eval.rrd
threads: 2
out: runs/finetune_tabletop
logger: none                 # also send the fine-tuning scalars to a TorchRL logger under ${out}: csv | tensorboard | wandb | mlflow

hydra:
  run:
    dir: ${out}
  output_subdir: null
  job:
    chdir: false
