# The data-efficiency study: test score against demonstrations per task, for each backbone
# (python recipes/data_efficiency.py; docs/tabletop_finetune.md has the measured table).
#   python recipes/data_efficiency.py                                   # the whole grid, 2 workers
#   python recipes/data_efficiency.py 'only=[10/*/*]'                   # just the 10-demo cells
#   python recipes/data_efficiency.py aggregate_only=true               # tables + plot from finished cells
defaults:
  - backbone@model: tiny_cpu   # scratch backbone (the shape of the shipped weights)
  - finetune@train: base       # the schema of `train` (FinetuneConfig, lavaman_rl.train.configs)
  - _self_
out: runs/data_efficiency      # cells in <out>/<n>demos/<backbone>/<task>/; results.json, table.md, data_efficiency.png
demos_root: null               # <root>/<task>/ DemoStores (train seeds 0, 2, 4, ...); null: ${out}/demos
tasks: [put-block-in-bowl, packing-boxes-pairs, packing-objects-seq, packing-objects-inter-seq]
mode: seen
backbones:                     # column -> init: a shipped name, a save_lavaman directory, or null (random init)
  pretrained: tiny-tabletop
  scratch: null
budgets:                       # in run order; the same steps and checkpoints for every backbone
  - {n_demos: 10, steps: 1200, save_every: 300}
  - {n_demos: 1, steps: 300, save_every: 100}
  - {n_demos: 100, steps: 1200, save_every: 300}
only: null                     # list of "<n>/<backbone>/<task>" patterns (fnmatch) restricting the cells run
aggregate_only: false          # skip training; rebuild the outputs from the finished cells
sources: null                  # results directories of earlier studies merged before this one's cells (one table, one plot)
workers: 2                     # cells fine-tuned at once (processes)
threads: 1                     # torch threads per worker
model:
  text_encoder: minilm
train:                         # FinetuneConfig (steps / save_every come from budgets)
  warmup_steps: 30
eval:
  n_val: 50                    # val seeds per checkpoint (the checkpoint is chosen on these)
  n_test: 50                   # test seeds, read once per cell
  n_train_scenes: 10           # training scenes replayed with the chosen checkpoint (memorisation)

hydra:
  run:
    dir: ${out}
  output_subdir: null
  job:
    chdir: false
