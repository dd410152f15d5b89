# @package _global_
# The plain single-image MAE row of the paper's tables (docs/reproduce.md): the pairs, schedule and
# architecture of `tiny-tabletop`, but each sample is one image (its pair's start or goal) with 75 % of
# its patches hidden in both branches and no instruction (pretrain.pretext=mae, lavaman_rl.train.pretrain).
defaults:
  - tiny_tabletop
pretrain:
  pretext: mae
  language: false
  mask_ratio: 0.75     # MAE's ratio (He et al.); the goal pretext keeps 0.95
  model_overrides: {goal_residual: false, changed_weight: 0.0}   # nothing changes within one image
