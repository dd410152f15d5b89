# ManiSkill3 behaviour cloning on frozen LaVA-Man features, one committed record per cell (recipes/bc_maniskill.py).
#   python recipes/bc_maniskill.py                                     # run the cells without a record
#   python recipes/bc_maniskill.py action=status                       # cells done / left, wall time, estimate
#   python recipes/bc_maniskill.py action=aggregate                    # tables and plots from the records only
#   python recipes/bc_maniskill.py "only=['10demos/random/*']"         # a subset (fnmatch on <n>demos/<method>/<task>/seed<s>)
defaults:
  - bc@bc: base               # the schema of `bc` (BCConfig, lavaman_rl.train.configs); a cell trains with bc.seed + its seed
  - _self_
action: run                  # run | status | aggregate
out: runs/bc_maniskill
records: ${out}/records      # <n>demos/<method>/<task>/seed<s>.json; the grasping study's are docs/results/maniskill_bc
work: ${out}                 # demos/, rollouts/ (scratch, never needed once a record is written)
only: null
tasks: [PickCube-v1, StackCube-v1, PushCube-v1]
methods: [pretrained, random]  # pretrained: backbone_ckpt; random: its architecture randomly initialised; state_only: no image
budgets: [10]                # demonstrations per task (a curve: [30, 100, 300])
seeds: 1                     # BC seeds per cell (the statistics' runs)
backbone_ckpt: tiny-tabletop # shipped weights (lavaman_rl.modules.zoo) or a save_lavaman directory
random_init_seed: 12345
image_size: [128, 128]       # ManiSkill base_camera render size (H, W), of the demos and of the evaluation env
# What the backbone sees: "model" resizes every frame to the backbone's pretraining size
# (tiny-tabletop: 160 x 80, H x W, the tabletop suite's 2:1 top-down map; a 128 x 128 frame is
# stretched by 1.25 vertically and squeezed by 0.625 horizontally); "native" feeds the camera frame
# as it is (the position grid is interpolated); or [H, W], multiples of the patch size.
backbone_image_size: model
pool: mean                   # fused-token pooling of the feature transform: mean | mean_max
# The controller of the demos and of the evaluation env: pd_joint_pos (the planner's own), or one that
# ManiSkill's BC / diffusion-policy baselines use (pd_ee_delta_pos, pd_ee_delta_pose), into which each
# planned demo is replayed (ManiSkillEnv.demo).
control_mode: pd_joint_pos
# What the MLP regresses (each component standardised over the demo steps): joint_delta = every arm-joint
# target minus that joint's position, the gripper as it is (pd_joint_pos only); absolute = the demos'
# actions as recorded (an end-effector controller's normalised deltas).
action_coding: joint_delta
# State parts (env.state_layout) the MLP does not see. Without the joint velocities, as in R3M's
# proprioception (joint positions): with them the policy copies the demos' velocities and drifts
# (docs/maniskill.md, "What makes it learn").
state_exclude: [qvel]
# Observation history and action chunks (ManiSkill's diffusion-policy baseline: 2, 16, 8): the MLP reads
# the last obs_horizon observations and predicts pred_horizon actions, of which act_horizon are executed
# before it predicts again. 1, 1, 1: one observation, one action.
obs_horizon: 1
pred_horizon: 1
act_horizon: 1
workers: 1                   # cells at once (processes)
threads: 1                   # torch threads per cell
record: true                 # each cell's first test episode to ${work}/rollouts/<cell>.rrd

demos:
  root: null                 # directory with <task>[@<control_mode>]/episodes; null: ${work}/demos
  seed0: 0                   # demo scenes seed0, seed0 + 1, ... until the largest budget succeeds
  max_tries: 40              # scenes tried per task at most

bc:                          # BCConfig: val evaluations every eval_every (1,000) steps; the best is tested
  steps: 2000

eval:
  n_val: 5                   # val episodes per evaluation (scenes 100000 + i); the best checkpoint is tested
  n_test: 20                 # test episodes, read once per cell (scenes 200000 + i)
  # Steps per rollout: one number, or per task. The motion-planned demos are longer than ManiSkill's
  # registered 50-step limit (PickCube 49-88 steps, PushCube 62-77, StackCube 94-120), so a policy
  # that imitates them needs more.
  max_steps:
    PickCube-v1: 100
    StackCube-v1: 150
    PushCube-v1: 100
    default: 150

hydra:
  run:
    dir: ${out}
  output_subdir: null
  job:
    chdir: false
