# Referring-expression grounding (paper Table 3(a)): a box-regression head on a LaVA-Man backbone,
# accuracy at IoU >= 0.25 per clutter level (OCID-Ref protocol). With data.root=null the recipe renders
# simulated cluttered OOPP scenes in the OCID-Ref layout; point data.root at a real OCID-Ref copy
# (<root>/OCID-Ref/{train,val}_expressions.json + <root>/OCID-dataset/...) to run the real benchmark.
defaults:
  - grounding@train: base      # the schema of `train` (GroundingConfig, lavaman_rl.train.configs)
  - _self_
  - override hydra/hydra_logging: disabled
  - override hydra/job_logging: disabled

out: runs/grounding_ocid

data:
  root: null                 # OCID-Ref layout root; null = generate into ${out}/data
  train_split: train
  eval_split: val
  generate: {train_scenes: 120, eval_scenes: 45, per_scene: 3, workers: 2, object_split: train}

backbones:                   # method name -> shipped weights name (tiny-tabletop), save_lavaman directory or "scratch:<preset>"
  scratch: "scratch:tiny"
image_size: [224, 224]       # used by scratch backbones; checkpoints keep their own size
text_encoder: minilm

threads: 2

hydra:
  run:
    dir: ${out}
  output_subdir: null
