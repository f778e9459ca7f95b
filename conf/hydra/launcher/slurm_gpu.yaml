# One sweep job per GPU on a SLURM cluster (submitit): hydra/launcher=slurm_gpu
# hydra.launcher.partition=NAME [hydra.launcher.account=...]. Jobs of one multirun run
# in parallel, each a row x seed; a job finds what earlier jobs finished and skips it.
defaults:
  - submitit_slurm

timeout_min: 720
nodes: 1
tasks_per_node: 1
gpus_per_node: 1
cpus_per_task: 16
mem_gb: 120
partition: null
array_parallelism: 32
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
