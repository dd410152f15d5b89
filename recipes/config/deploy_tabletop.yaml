# Camera-to-robot deployment path in simulation (recipes/deploy_tabletop.py, docs/deploy.md)
#   python recipes/deploy_tabletop.py policy=oracle episodes=5
#   python recipes/deploy_tabletop.py policy=runs/ft cameras='[front,left]' task=put-block-in-bowl
policy: oracle               # oracle (the task's own, from simulator state) | fine-tuning run dir | checkpoint dir (head.json)
task: put-block-in-bowl      # a pick-and-place task of lavaman_rl.envs.tabletop.TASKS
split: test                  # CLIPort seeds: train 0,2,.. / val 1,3,.. / test 10001,10003,..
mode: seen
episodes: 5
cameras: [front, left, right]  # perspective cameras of the simulated rig (lavaman_rl.deploy.sim.RIG), 1 to 3
image_size: [480, 640]       # (height, width) of every camera's frames
fov_y: 45.0                  # vertical field of view (degrees)
fill_holes: true             # unseen cells take the nearest observed cell (false: height 0, colour 0)
depth_noise: 0.0             # std (m) of Gaussian noise added to every depth reading (a real sensor's stand-in)
figure: null                 # PNG of the first step's reconstructed maps beside the env's own
threads: 2
progress: true
out: runs/deploy_tabletop

hydra:
  run:
    dir: ${out}
  output_subdir: null
  job:
    chdir: false
