# Oracle demonstrations for one tabletop task (recipes/generate_demos.py)
#   python recipes/generate_demos.py task=put-block-in-bowl split=train n=100 out=data/demos/put-block-in-bowl-train
#   python recipes/generate_demos.py task=separating-piles split=test n=20 out=/tmp/sp workers=2
#   python recipes/generate_demos.py n=5000 out=/shared/demos/pbb executor=ray ray.address=auto   # on a Ray cluster
task: put-block-in-bowl
split: train        # train | val | test (CLIPort seeds: 0,2,4.. / 1,3,5.. / 10001,10003..)
mode: seen          # colour/object variant: seen | unseen | full
n: 10               # successful demonstrations to save
out: data/demos/${task}-${split}
max_tries: null     # at most this many seeds tried by one call (null: until n are saved)
executor: local     # local (workers processes) | ray (lavaman_rl.data.executors)
workers: 2          # local processes (one env each); with executor=ray and no address, the CPUs of the local Ray instance
seeds_per_task: 10  # seeds per task (the unit that is run, retried and skipped on a rerun)
ray:
  address: null     # null: start Ray on this machine; auto: join the cluster of this node; ray://HOST:10001
  max_retries: 3    # reruns of a task whose process died
  cpus_per_task: 1
progress: true
threads: 1          # torch threads of the driver process

hydra:
  run:
    dir: ${out}/.hydra
  output_subdir: null
  job:
    chdir: false
