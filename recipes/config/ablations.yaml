# The ablations of paper Fig. 6 (python recipes/ablations.py; docs/ablations.md).
#   python recipes/ablations.py                                   # every variant in turn, then the outputs
#   python recipes/ablations.py variant=no_fusion                 # one variant (one job of a sweep)
#   python recipes/ablations.py -m variant=base,no_fusion,no_oopp,symmetric_mask,mask_0.5,mask_0.75,mask_0.9
#   python recipes/ablations.py -m hydra/launcher=slurm hydra.launcher.partition=gpu variant=base,no_fusion
#   python recipes/ablations.py aggregate_only=true               # results.json, table.md, ablations.png
defaults:
  - finetune@finetune.train: base  # the schema of `finetune.train` (FinetuneConfig, lavaman_rl.train.configs)
  - pretext@pretext: base       # the schema of `pretext` (PretextSpec: held-out pairs, goal mask 0.95 for every variant, start whole)
  - _self_
out: runs/ablations             # shared by every variant: data/, demos/, variants/<name>/, finetune/, outputs
variant: null                   # one variant name: run only it and skip the outputs (a sweep's job)
variants: null                  # the variants of the study (null: every one below), e.g. [base,no_fusion]
mask_ratios: [0.5, 0.75, 0.9, 0.95]  # paper Fig. 6b; the base's ratio (pretrain.mask_ratio) is the base itself
aggregate_only: false           # no training: the outputs from the finished variants
data_only: false                # build the shared pair set and demonstrations, then stop (before a sweep)
dry_run: false                  # write out/plan.json (variants, their switches, config differences) and stop
threads: null                   # torch threads for fine-tuning (null: torch's default)

pretrain:                       # every variant = the pretraining recipe's config + these overrides + its switch
  config: pretrain_goal_image   # recipes/config/pretrain_goal_image.yaml
  overrides: []                 # Hydra overrides, quoted: '["pretrain.steps=1000","pretrain_preset=b16"]'

finetune:                       # the same demos budget, steps, seed and episodes for every variant
  tasks: [put-block-in-bowl]    # []: pretext metrics only
  n_demos: 10
  steps: 600
  save_every: 200
  n_val: 20                     # val seeds per checkpoint (the checkpoint is chosen on these)
  n_test: 50
  n_train_scenes: 0
  mode: seen
  demos_root: null              # <root>/<task>/ DemoStores (train seeds); null: ${out}/demos
  train:                        # FinetuneConfig fields (steps / save_every from above); others keep their defaults
    batch_size: 8
    lr: 5.0e-4
    backbone_lr: 1.0e-4
    warmup_steps: 30
    seed: 0
    place_head: expanded

hydra:
  run:
    dir: ${out}
  sweep:
    dir: ${out}/sweep           # Hydra's files and, with hydra/launcher=slurm, the Slurm logs (.submitit/)
    subdir: ${hydra.job.num}
  output_subdir: null
  job:
    chdir: false
