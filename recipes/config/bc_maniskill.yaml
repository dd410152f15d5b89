# ManiSkill3 behaviour cloning on frozen LaVA-Man features (recipes/bc_maniskill.py).
#   python recipes/bc_maniskill.py                                         # 10 planner demos per task, 1 BC seed, 20 rollouts
#   python recipes/bc_maniskill.py backbone_ckpt=DIR                       # a save_lavaman directory instead of the shipped weights
#   python recipes/bc_maniskill.py demos.per_task=100 seeds='[0,1,2]' eval.episodes=100 bc.steps=20000
# Re-running with the same `out` reuses the demos (and the seeds already tried) and every finished BC run.
defaults:
  - bc@bc: base               # the schema of `bc` (BCConfig, lavaman_rl.train.configs); its seed is each run's of `seeds`
  - _self_
out: runs/bc_maniskill
tasks: [PickCube-v1, StackCube-v1, PushCube-v1]
seeds: [0]                   # BC seeds (policy init and minibatch order)
backbone_ckpt: tiny-tabletop # shipped weights (lavaman_rl.modules.zoo) or a save_lavaman directory
methods: [pretrained, random]  # pretrained: the backbone above; random: the same architecture randomly initialised; state_only: no image
random_init_seed: 12345
image_size: [128, 128]       # ManiSkill base_camera render size (H, W), of the demos and of the evaluation env
# What the backbone sees: "model" resizes every frame to the backbone's pretraining size
# (tiny-tabletop: 160 x 80, H x W, the tabletop suite's 2:1 top-down map; a 128 x 128 frame is
# stretched by 1.25 vertically and squeezed by 0.625 horizontally); "native" feeds the camera frame
# as it is (the position grid is interpolated); or [H, W], multiples of the patch size.
backbone_image_size: model
pool: mean                   # fused-token pooling of the feature transform: mean | mean_max
# What the MLP regresses (each component standardised over the demo steps): joint_delta = every arm-joint
# target minus that joint's position, the gripper as it is; absolute = the demos' actions as recorded.
# The env always receives absolute pd_joint_pos targets (docs/maniskill.md, "Actions").
action: joint_delta
# The controller of the demos and of the evaluation env: pd_joint_pos (the planner's own), or one that
# ManiSkill's BC / diffusion-policy baselines use (pd_ee_delta_pos, pd_ee_delta_pose), into which each
# planned demo is replayed (ManiSkillEnv.demo; then action=absolute: the actions are deltas already).
control_mode: pd_joint_pos
# Observation history and action chunks (ManiSkill's diffusion-policy baseline: 2, 16, 8): the MLP reads
# the last obs_horizon observations and predicts pred_horizon actions, of which act_horizon are executed
# before it predicts again. 1, 1, 1: one observation, one action.
obs_horizon: 1
pred_horizon: 1
act_horizon: 1
# State parts (env.state_layout) the MLP does not see. Without the joint velocities, as in R3M's
# proprioception (joint positions): with them the policy copies the demos' velocities and drifts
# (docs/maniskill.md, "What makes it learn").
state_exclude: [qvel]
threads: 2
rrd: rollouts.rrd            # Rerun file (under out) of the final evaluations' first episodes

demos:
  root: null                 # directory with <task>/episodes (recipes/generate_maniskill_demos.py out=ROOT/<task>); null: ${out}/demos
  per_task: 10               # successful motion-planned demonstrations per task
  seed0: 0                   # demo scenes seed0, seed0 + 1, ... until per_task succeed
  max_tries: 40              # scenes tried per task at most

bc:
  steps: 2000
  eval_every: 2000           # evaluations during training (the last one is at bc.steps)

eval:
  episodes: 20               # rollouts per (backbone, task, BC seed) and evaluation
  seed0: 100000              # evaluation scenes seed0, seed0 + 1, ... (disjoint from the demo scenes)
  # Steps per rollout: one number, or per task. The motion-planned demos are longer than ManiSkill's
  # registered 50-step limit (the 10 demos per task of docs/maniskill.md: PickCube 49-88 steps,
  # PushCube 62-77, StackCube 94-120), so a policy that imitates them needs more.
  max_steps:
    PickCube-v1: 100
    StackCube-v1: 150
    PushCube-v1: 100
    default: 150
  record: 2                  # episodes of each final evaluation logged to ${rrd}

hydra:
  run:
    dir: ${out}
  output_subdir: null
  job:
    chdir: false
