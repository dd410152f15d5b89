# Goal-image pretraining (paper Sec. 3.1). `python recipes/pretrain_goal_image.py` with no arguments
# generates a small tabletop/OOPP pair set, trains the tiny preset on CPU for a few minutes,
# evaluates the pretext task and writes everything under `out`.
# Presets: pretrain_preset=tiny_cpu (default) | b16 (paper) | ref (reference code's registered model).
# Every knob of the run itself is a field of `pretrain` (lavaman_rl.train.pretrain.PretrainConfig, the
# ConfigStore schema pretrain/base shared with the main job and the kitchen recipe), e.g.
#   python recipes/pretrain_goal_image.py pretrain.steps=500 pretrain.batch_size=8 pretrain.language=false
defaults:
  - pretrain@pretrain: base     # the schema and its defaults
  - _self_
  - pretrain_preset: tiny_cpu   # after _self_: the preset's values win over the schema's defaults
  - override hydra/hydra_logging: disabled
  - override hydra/job_logging: disabled

out: runs/pretrain_goal_image
generate_only: false  # true: write the simulator pair sets and stop
logger: none          # also send the scalars to a TorchRL logger under ${out}: csv | tensorboard | wandb | mlflow

data:
  pairs: null        # a pair root (PairWriter format); null = generate from the simulator into ${out}/data
  heldout: null      # held-out pair root; null = the generated val-split pairs, or a pretrain.val_fraction split of `pairs`
  generate:          # simulator pairs: one pair per completed sub-goal of an oracle demonstration
    seed: 1000000        # first pretraining seed (lavaman_rl.data.seeds: the pretrain range, disjoint from every
    heldout_seed: 100000 # fine-tuning train/val/test seed); held-out pairs from the pretext_heldout range
    workers: 1       # local processes for the simulator rollouts
    executor: local  # local (workers processes) | ray (lavaman_rl.data.executors)
    seeds_per_task: 25  # seeds per task (the unit that is run, retried and skipped on a rerun)
    ray:
      address: null  # null: start Ray on this machine; auto: join the cluster of this node
      max_retries: 3
      cpus_per_task: 1
    train: {put-block-in-bowl: 600, stack-block-pyramid-seq: 200, packing-seen-objects-seq: 30}  # ~2,170 pairs, ~3 min
    heldout: {put-block-in-bowl: 10, stack-block-pyramid-seq: 5, packing-seen-objects-seq: 2}
    heldout_inter: {}  # OOPP held-out classes (val split), e.g. {packing-objects-inter-seq: 200}

hydra:
  run:
    dir: ${out}
  output_subdir: null
