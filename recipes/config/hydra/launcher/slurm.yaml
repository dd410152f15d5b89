# Slurm launcher for a Hydra multirun of any recipe (hydra-submitit-launcher: pip install -e ".[sweep]"):
#   python recipes/<recipe>.py -m hydra/launcher=slurm hydra.launcher.partition=gpu <sweep overrides>
# One Slurm job per point of the sweep (one job array); the submitting command waits for them, and
# each job's log is in ${hydra.sweep.dir}/.submitit/<job id>/. Every key below is a
# hydra.launcher.<key>=... override; the plugin's other keys (qos, account, constraint, gres,
# mem_per_gpu, additional_parameters, ...) are there too.
defaults:
  - submitit_slurm

partition: null        # sbatch --partition (null: the cluster's default)
nodes: 1
tasks_per_node: 1      # one process per job; the recipes are single-process (torchrun for DDP is separate)
gpus_per_node: 1       # null on CPU-only partitions
cpus_per_task: 8
mem_gb: 32
timeout_min: 240       # a job killed at the limit resumes on a rerun of the same sweep (the recipes resume)
array_parallelism: 16  # jobs of the array running at once
setup:                 # shell lines run in the job before the recipe: nothing may download at run time
  - export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
