# A DemoStore as a LeRobotDataset (codebase v3.0), or a LeRobot dataset back into a store (docs/lerobot.md).
#   python recipes/lerobot_dataset.py store=runs/demos/put-block-in-bowl out=runs/lerobot/put-block-in-bowl
#   python recipes/lerobot_dataset.py action=import dataset=runs/lerobot/put-block-in-bowl store=runs/demos/from_lerobot
defaults:
  - _self_
  - override hydra/hydra_logging: disabled
  - override hydra/job_logging: disabled
action: export          # export | import
store: ???              # the DemoStore directory (read by export, appended to by import)
out: null               # export: the new dataset's root (a new or empty directory)
dataset: null           # import: a LeRobot v3.0 dataset root
fps: 10                 # info.json fps; one tabletop step is one pick-and-place primitive, so it is nominal
robot_type: null        # info.json robot_type, e.g. ur5e (tabletop), panda (Franka Kitchen, ManiSkill)

hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
