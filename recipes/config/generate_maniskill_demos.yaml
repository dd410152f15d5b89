# Motion-planned ManiSkill3 demonstrations (recipes/generate_maniskill_demos.py)
#   python recipes/generate_maniskill_demos.py task=StackCube-v1 n=20 out=data/maniskill/StackCube
#   python recipes/generate_maniskill_demos.py task=StackCube-v1 n=2000 max_tries=4000 out=/shared/ms/StackCube executor=ray ray.address=auto
task: PickCube-v1
n: 5                 # successful demonstrations to save
seed0: 0             # scenes seed0, seed0 + 1, ... until n succeed (at most max_tries)
max_tries: 50
image_size: [128, 128]
out: data/maniskill/${task}
pairs: true          # also write (first frame, last frame, instruction) pretraining pairs to ${out}/pairs
executor: local      # local (workers processes) | ray (lavaman_rl.data.executors)
workers: 1           # local processes; with executor=ray and no address, the CPUs of the local Ray instance
seeds_per_task: 4    # seeds per task (the unit that is run, retried and skipped on a rerun)
ray:
  address: null      # null: start Ray on this machine; auto: join the cluster of this node; ray://HOST:10001
  max_retries: 3     # reruns of a task whose process died
  cpus_per_task: 1
progress: true

hydra:
  run:
    dir: ${out}/.hydra
  output_subdir: null
  job:
    chdir: false
