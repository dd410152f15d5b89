# OOPP demonstrations + pretraining pairs (recipes/generate_oopp.py)
#   python recipes/generate_oopp.py out=data/oopp n=100 workers=2
#   python recipes/generate_oopp.py out=/shared/oopp n=5000 executor=ray ray.address=auto   # on a Ray cluster
tasks:
  - packing-objects-seq
  - packing-objects-intra-seq
  - packing-objects-inter-seq
  - packing-objects-group
  - packing-objects-intra-group
  - packing-objects-inter-group
split: train        # train | val | test (CLIPort seeds: 0,2,4.. / 1,3,5.. / 10001,10003..)
n: 10               # successful demonstrations per task
out: data/oopp
pairs: true         # also write (first frame, last frame, instruction) pairs to ${out}/pairs
library: null       # manifest of an imported library (default: the embedded one)
executor: local     # local (workers processes) | ray (lavaman_rl.data.executors)
workers: 1          # local processes (all tasks share them); with executor=ray and no address, the CPUs of the local Ray instance
seeds_per_task: 5   # seeds per task (the unit that is run, retried and skipped on a rerun)
ray:
  address: null     # null: start Ray on this machine; auto: join the cluster of this node; ray://HOST:10001
  max_retries: 3    # reruns of a task whose process died
  cpus_per_task: 1
progress: true

hydra:
  run:
    dir: ${out}/.hydra_runs/${now:%Y%m%d-%H%M%S}
  output_subdir: null
  job:
    chdir: false
