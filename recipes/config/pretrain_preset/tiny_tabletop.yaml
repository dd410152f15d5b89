# @package _global_
# The shipped `tiny-tabletop` weights (docs/model_card_tiny_tabletop.md): ~24k simulator pairs from
# nine tabletop / OOPP tasks (scenes of the pretraining seed range only, lavaman_rl.data.seeds), ~540
# held-out pairs from held-out pretext scenes of every task and ~440 from OOPP held-out classes,
# trained on 2 CPU cores (8,000 steps of the 12,000-step schedule: pretrain.stop_after=8000).
data:
  generate:
    workers: 2
    train: {put-block-in-bowl: 2600, stack-block-pyramid-seq: 600, towers-of-hanoi-seq: 500,
            packing-boxes-pairs: 600, assembling-kits-seq: 700, packing-objects-seq: 1000,
            packing-objects-group: 400, separating-piles: 150, packing-seen-objects-seq: 150}
    heldout: {put-block-in-bowl: 60, stack-block-pyramid-seq: 12, towers-of-hanoi-seq: 10,
              packing-boxes-pairs: 12, assembling-kits-seq: 14, packing-objects-seq: 30,
              packing-objects-group: 10, separating-piles: 5, packing-seen-objects-seq: 10}
    heldout_inter: {packing-objects-inter-seq: 150}
pretrain:
  resized_copy: true   # train on the pairs resized once to 160x80, not per sample
  preset: tiny
  image_size: [160, 80]
  # changed patches (true start→goal change > 0.02) weigh 1 + 20 in the loss: ~4 % of the patches change,
  # and with the plain MSE the static scene dominates (docs/pretraining.md, "Changed-patch weighting")
  model_overrides: {goal_residual: true, changed_weight: 20.0}
  batch_size: 32
  base_lr: 8.0e-3      # lr = 8e-3 * 32 / 256 = 1e-3
  min_lr: 1.0e-5
  warmup_steps: 500
  steps: 12000
  amp: fp32            # tiny matmuls: bf16 no faster on these CPUs (measured, docs/pretraining.md)
  threads: 1
  log_every: 50
  eval_every: 500
  viz_every: 1000
  save_every: 500
  keep_last: 30
  eval_batches: 12
