# The lift of pretraining over scratch, replicated and paired (python recipes/lift_study.py;
# docs/lift_study.md). Each cell's record is committed under `records`; a later clone on any machine
# continues from them:
#   python recipes/lift_study.py                     # run the cells without a record (workers at a time)
#   python recipes/lift_study.py action=status       # cells done / left, wall time and the estimate for the rest
#   python recipes/lift_study.py action=aggregate    # results.json, table.md, lift_study.png from the records only
#   python recipes/lift_study.py "only=['*/scratch/*/run0']"   # a subset (fnmatch on <n>demos/<backbone>/<task>/run<r>)
defaults:
  - backbone@model: tiny_cpu   # scratch backbone (the shape of the shipped weights)
  - finetune@train: base       # the schema of `train` (FinetuneConfig)
  - _self_
  - override hydra/hydra_logging: disabled
  - override hydra/job_logging: disabled
action: run                    # run | status | aggregate
records: docs/results/lift_study   # committed: records/<n>demos/<backbone>/<task>/run<r>.json and the outputs
work: runs/lift_study          # checkpoints and scratch files (never needed once a record is written)
demos_root: null               # <root>/<task>/ DemoStores of train seeds 0, 2, 4, ...; null: ${work}/demos
# Task set, fixed by rule before any score of these weights: the four tasks of the data-efficiency
# study's config (one Ravens colour-language task, one Ravens packing task, and OOPP's seen-class task
# with its unseen-class twin, which trains on the seen-class demonstrations and so costs no training).
# Chosen for cost and coverage of the three kinds; the paper's full 16-task protocol is recipes/reproduce.py's.
tasks: [put-block-in-bowl, packing-boxes-pairs, packing-objects-seq, packing-objects-inter-seq]
demo_task: {packing-objects-inter-seq: packing-objects-seq}   # CLIPort: unseen-class tasks train on the seen ones
mode: seen
backbones:                     # column -> init: a shipped name, a save_lavaman directory, or null (random init)
  shipped: tiny-tabletop
  scratch: null
  no_language: tiny-tabletop-no-language   # pretrained on the same pairs with empty instructions
  mae: tiny-tabletop-mae       # a plain single-image masked autoencoder on the same images (no goal, no language)
baseline: scratch
compare: [[shipped, mae]]      # more paired differences [a, b] (a − b) beside every backbone − baseline: goal-image pretext vs reconstruction
runs: 3                        # run r: demonstrations r*n_demos ... (r+1)*n_demos - 1 of the store, seed train.seed + r
n_demos: 10
steps: 1200
save_every: 300                # 4 checkpoints, chosen on val
only: null
workers: 2                     # cells at once (processes); cells sharing a training run in one worker, in order
threads: 1                     # torch threads per worker
train:                         # FinetuneConfig (steps / save_every / seed per run come from above)
  warmup_steps: 30
  map_stride: 2                # half-resolution maps, 3x cheaper steps (docs/tabletop_finetune.md, "Half-resolution maps")
eval:
  n_val: 50                    # val seeds per checkpoint (selection)
  n_test: 50                   # test seeds, read once per cell

hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
