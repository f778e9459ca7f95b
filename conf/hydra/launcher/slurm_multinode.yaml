# One training over several GPU nodes of a SLURM cluster (submitit): one task per GPU,
# which Lightning's SLURM environment turns into the DDP / FSDP ranks (it checks that
# nodes x tasks_per_node = trainer.num_nodes x trainer.devices). The shape comes from the
# trainer group, so the two cannot disagree:
#   python -m deepsight.prepare +ablation=full size=paper ...          # once: caches on the shared disk
#   python -m deepsight.train -m hydra/launcher=slurm_multinode hydra.launcher.partition=NAME \
#     +ablation=full size=paper trainer=fsdp trainer.num_nodes=2 trainer.devices=8 require_prepared=true ...
# (-m: Hydra hands the job to the launcher; one job here, not a sweep.)
defaults:
  - submitit_slurm

nodes: ${trainer.num_nodes}
tasks_per_node: ${trainer.devices}  # an int: trainer.devices=auto cannot size a SLURM job
gpus_per_node: ${trainer.devices}
cpus_per_task: 8
mem_gb: 480
timeout_min: 2880
partition: null
array_parallelism: 1
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
