# `make demo`: the end-to-end main job on the embedded default (2 CPU cores, < ~30 min on an idle machine).
#   demos (oracle) -> goal-image pairs -> a short pretraining here -> fine-tune the shipped weights, the
#   short pretraining and scratch on the same demos -> checkpoint chosen on val seeds -> test episodes
#   -> table with 95 % intervals, results.json (with the lift over scratch), results.png, rollouts .rrd
# Every stage reuses its outputs when present (re-running resumes).
defaults:
  - backbone@model: tiny_cpu   # the network of every method: the shipped weights' shape
  - pretrain@pretrain: base     # schemas (lavaman_rl.train.configs): PretrainConfig, FinetuneConfig
  - finetune@finetune: base
  - _self_
out: runs/main_job
threads: 2
mode: seen
# Evaluated tasks, fixed by rule before any score: the lift study's task set (recipes/config/lift_study.yaml)
# without packing-boxes-pairs, the one whose episodes take up to 20 actions (its evaluation alone would
# exceed the job's 30-minute budget). One model is fine-tuned on all of them.
tasks: [put-block-in-bowl, packing-objects-seq, packing-objects-inter-seq]
demo_task: {packing-objects-inter-seq: packing-objects-seq}  # CLIPort: unseen-class tasks train on the seen ones
n_demos: 10                    # fine-tuning episodes per demo task (train seeds 0, 2, 4, ...)
pretrain_seed: 1000000         # first pretraining scene (lavaman_rl.data.seeds: never a train, val or test scene)
pretrain_episodes:             # oracle episodes per task whose sub-goal (start, goal, instruction) pairs pretrain the model
  put-block-in-bowl: 60        # (no actions used; seeds from pretrain_seed, disjoint from the fine-tuning demos)
  packing-boxes-pairs: 20
  packing-objects-seq: 20
  stack-block-pyramid-seq: 10
methods: [shipped, lavaman, scratch]  # shipped: the shipped weights; lavaman: pretrained here (stage 3);
                               # scratch: no pre-training; no_language: pretrained here with a blank instruction
shipped_weights: tiny-tabletop # name (modules/zoo.py) or save_lavaman directory of the `shipped` row
pretrain:                      # the short pretraining of the `lavaman` row (network: `model`)
  preset: ${model.preset}
  image_size: ${model.image_size}
  model_overrides:             # added to model.overrides
    changed_weight: 20.0       # changed-patch loss weight, as for the shipped weights (docs/pretraining.md)
  batch_size: 16
  base_lr: 8.0e-3              # lr = base_lr * batch / 256 (5e-4)
  warmup_steps: 30
  steps: 600
  amp: fp32                    # tiny matmuls: bf16 no faster on these CPUs (docs/pretraining.md)
  eval_every: 150              # a quarter of the steps
  viz_every: 150
  save_every: 150
  threads: ${threads}
finetune:
  steps: 360
  warmup_steps: 30
  map_stride: 2                # half-resolution affordance maps, as the lift study (docs/tabletop_finetune.md, "Half-resolution maps")
  save_every: 120              # 3 checkpoints to choose from on val seeds
eval:
  n_val: 30                    # val seeds per task per checkpoint
  n_test: 50                   # test seeds per task (paper: 100); 95 % bootstrap intervals over them
  select_on_val: true

hydra:
  run:
    dir: ${out}
  output_subdir: null
  job:
    chdir: false
