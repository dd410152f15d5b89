# The CPU backbone's shape, read by the CPU pretraining preset (pretrain_preset/tiny_cpu.yaml, as `model`)
# and by the fine-tuning default (finetune_tabletop.yaml, as `model`), so a scratch fine-tune and a
# fine-tune of the default pretraining output build the same network.
# tiny (2 + 2 blocks, width 192, decoder 2 x 128) at patch 16 (the LavaManConfig default) on half-resolution
# tabletop maps: 320x160 -> 160x80, a 10x5 token grid (one token per 32 px of the full map).
preset: tiny
image_size: [160, 80]
# the head predicts start + change (zero-initialised): with ~1 % of pixels changing between start and
# goal, copying the start image is a strong baseline a small CPU run otherwise never reaches (docs/pretraining.md)
overrides: {goal_residual: true}
