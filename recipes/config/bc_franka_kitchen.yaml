# Franka Kitchen behaviour cloning on frozen LaVA-Man features (paper Table 3b; R3M's protocol).
#   python recipes/bc_franka_kitchen.py                              # embedded default (~15 min, 2 CPU cores)
#   python recipes/bc_franka_kitchen.py backbone_ckpt=runs/pretrain/model   # a pretrained backbone
#   python recipes/bc_franka_kitchen.py demos.per_task=25 views='[left_cap,right_cap]' seeds='[0,1,2]' \
#       bc.steps=20000 eval.episodes=50 pretrain.steps=2000           # full protocol
# Re-running with the same `out` reuses the demos, the pretraining run and every finished BC run.
defaults:
  - pretrain@pretrain: base    # schemas (lavaman_rl.train.configs): PretrainConfig, BCConfig
  - bc@bc: base
  - _self_
out: runs/bc_franka_kitchen
tasks: [turn_knob, open_door, flip_switch, open_microwave, slide_door]
views: [left_cap]            # full protocol: [left_cap, right_cap]
seeds: [0]                   # full protocol: [0, 1, 2]
backbone_ckpt: null          # shipped weights name (tiny-tabletop) or save_lavaman directory; null: quick kitchen pretraining
random_baseline: true        # the same policy on a randomly initialised backbone
methods: [pretrained, random]  # which backbones this invocation trains (finished runs in ${out}/runs are reused)
rrd: rollouts.rrd            # Rerun file (under out) of the evaluation rollouts
pool: mean                   # fused-token pooling of the feature transform: mean | mean_max
threads: 2

demos:
  root: null                 # DemoStore directory; null: ${out}/demos
  per_task: 10               # full protocol: 25
  seed: 0
  noise: 0.05                # expert action noise std
  r3m_root: null             # local copy of R3M's final_paths_multiview_rb_200: imported instead of generated
  executor: local            # who runs the expert rollouts: local (workers processes) | ray (lavaman_rl.data.executors)
  workers: 1                 # local processes; with executor=ray and no address, the CPUs of the local Ray instance
  seeds_per_task: 5          # seeds per task (the unit that is run, retried and skipped on a rerun)
  ray:
    address: null            # null: start Ray on this machine; auto: join the cluster of this node
    max_retries: 3
    cpus_per_task: 1

starts_per_demo: 4           # kitchen pretraining pairs: start frames per demo (first frame + evenly spaced ones); goal = last frame

pretrain:                    # quick `tiny` goal-image pretraining on kitchen (start, goal, instruction) pairs (PretrainConfig)
  steps: 400                 # ~0.3 s of CPU per step for `tiny` at 224 x 224, batch 8
  model_overrides:           # LavaManConfig fields; the residual goal head starts from copying the start
    goal_residual: true      # image (see docs/model.md), the CPU pretraining default
  base_lr: 1.5e-3
  warmup_steps: ${max:1,${floordiv:${.steps},10}}
  eval_every: ${max:50,${floordiv:${.steps},3}}
  viz_every: ${.eval_every}
  save_every: ${.eval_every}
  eval_batches: 2
  threads: ${threads}

bc:                          # BCConfig; its seed is each run's seed of `seeds`
  steps: 2000                # full protocol: 20000

eval:
  episodes: 10               # full protocol: 50
  record: 1                  # episodes of each run's final evaluation logged to rollouts.rrd

hydra:
  run:
    dir: ${out}
  output_subdir: null
  job:
    chdir: false
