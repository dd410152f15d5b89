# The paper's tabletop tables in its protocol, resumable from committed records (python recipes/reproduce.py;
# docs/reproduce.md). Each cell (backbone x budget x run) is one multi-task fine-tuning, selected on val and
# tested once; its record is committed under `records`, and a later clone on any machine continues from them:
#   python recipes/reproduce.py table=1                    # run table 1's cells without a record
#   python recipes/reproduce.py table=1 action=status      # cells done / left, wall time and the estimate for the rest
#   python recipes/reproduce.py table=1 action=aggregate   # results.json, table.md, plot from the records only
#   python recipes/reproduce.py table=2 "only=['10demos/scratch/*']"   # a subset (fnmatch on <n>demos/<backbone>/run<r>)
#   python recipes/reproduce.py table=3a                   # grounding (paper Table 3a), node `grounding` below
#   python recipes/reproduce.py table=3b                   # Franka Kitchen (paper Table 3b), node `kitchen` below
#   python recipes/reproduce.py table=fig6                 # pretraining ablations (paper Fig. 6), node `fig6` below
defaults:
  - backbone@model: tiny_cpu   # scratch backbone (the shape of the shipped weights)
  - finetune@train: base       # the schema of `train` (FinetuneConfig)
  - grounding@grounding.train: base   # the schema of `grounding.train` (GroundingConfig: frozen backbone)
  - bc@kitchen.bc: base        # the schema of `kitchen.bc` (BCConfig: R3M's MLP, Adam 1e-3, batch 32)
  - pretext@fig6.pretext: base # the schema of `fig6.pretext` (PretextSpec: goal mask 0.95 for every variant, start whole, every held-out pair)
  - _self_
  - override hydra/hydra_logging: disabled
  - override hydra/job_logging: disabled
table: "1"                     # 1 (Ravens, paper Table 1) | 2 (OOPP, paper Table 2) | 3a (grounding) | 3b (Franka Kitchen) | fig6
action: run                    # run | status | aggregate
records: docs/results/reproduce   # committed: records/table<k>/<n>demos/<backbone>/run<r>.json and the outputs
work: runs/reproduce           # checkpoints, val caches, demos (never needed once a record is written)
demos_root: null               # <root>/<task>/ DemoStores of train seeds 0, 2, 4, ...; null: ${work}/demos
mode: seen
backbones:                     # row -> init: a shipped name, a save_lavaman directory, or null (random init)
  shipped: tiny-tabletop
  no_language: tiny-tabletop-no-language   # pretrained on the same pairs with empty instructions
  scratch: null
  mae: tiny-tabletop-mae       # a plain single-image masked autoencoder on the same images (no goal, no language)
baseline: scratch
budgets:                       # demonstrations per training task; run r trains on episodes r*n ... (r+1)*n - 1
  - {n_demos: 10, runs: 3, steps: 3600, save_every: 900}
  - {n_demos: 100, runs: 1, steps: 7200, save_every: 1800}
only: null
workers: 2                     # cells at once (processes)
threads: 1                     # torch threads per cell
train:                         # FinetuneConfig (steps / save_every / seed per run come from the budget)
  warmup_steps: 30
  map_stride: 2                # half-resolution affordance maps (docs/tabletop_finetune.md, "Half-resolution maps")
grounding:                     # table=3a (lavaman_rl.studies.grounding_table): rows x seeds, records table3a/<row>/seed<s>.json
  text_only: shipped           # a row with these weights and every image grey: what the instruction alone locates
  seeds: 3
  train:                       # GroundingConfig: the token head on frozen fused tokens (docs/reproduce.md, "Does the head learn here?")
    head: token
    steps: 3000
  data:                        # simulated OCID-style scenes, the same for every cell (rendered once into ${work}/grounding)
    train_scenes: 2400
    eval_scenes: 300
    per_scene: 3
    object_split: train
    scratch_like: tiny-tabletop  # the random-init row has this architecture
kitchen:                       # table=3b (lavaman_rl.studies.kitchen_table): rows x views x seeds x tasks, records table3b/<row>/<view>/seed<s>/<task>.json
  tasks: [turn_knob, open_door, flip_switch, open_microwave, slide_door]
  views: [left_cap, right_cap]
  seeds: 3
  demos:                       # scripted-expert demonstrations, both views, rendered once into ${work}/kitchen_demos
    per_task: 25
    seed: 0
    noise: 0.05
  bc:                          # BCConfig; a cell trains with seed + its seed, checkpoints every eval_every steps
    steps: 20000
    eval_every: 5000
  n_val: 10                    # val rollouts per checkpoint (seeds 100000 + i); the best is tested
  n_test: 50                   # test rollouts, read once (seeds 200000 + i)
  pool: mean                   # fused-token pooling of the frozen features
  scratch_like: tiny-tabletop  # the random-init row has this architecture
fig6:                          # table=fig6 (lavaman_rl.studies.fig6_table): records fig6/pretrain/<variant>.json, fig6/weights/<variant>/, fig6/finetune/
  pretrain_overrides: [pretrain_preset=tiny_tabletop]   # the base = recipes/config/pretrain_goal_image.yaml with these: the shipped weights' recipe
  end_at: 8000                 # the step of the 12,000-step schedule the shipped weights were taken at; the checkpoint kept is the lowest held-out loss up to it
  base: tiny-tabletop          # the base variant: that recipe's own weights (docs/model_card_tiny_tabletop.md), scored, not pretrained again
  mask_ratios: [0.5, 0.75, 0.9, 0.95]   # panel (b); the base's own ratio is the base
  finetune_config: lift_study  # fine-tuning cells: the lift study's protocol (recipes/config/lift_study.yaml); the base's cells are its records
  finetune_overrides: []
eval:
  n_val: 20                    # val seeds per task and checkpoint (selection on the average over the table's tasks)
  n_test: 100                  # test seeds per task, read once per cell (the paper's 100)

hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
