# Data-parallel over the GPUs of one node. Launch with torchrun or SLURM (submitit), not a
# local Hydra -m sweep: Lightning's DDP launcher re-runs the whole command.
defaults:
  - gpu
  - _self_
devices: auto
strategy: ddp
num_nodes: 1
