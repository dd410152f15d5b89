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
  warmup_steps: 30
  save_every: 100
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
