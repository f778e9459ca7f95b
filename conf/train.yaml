# python -m deepsight.train [+ablation=NAME] [trainer=cpu|gpu|ddp|fsdp] [key=value ...]
# Defaults are the full DeepSight configuration (DINOv3 world model over five BEV frames,
# adaptive CoT, lambda_world = 1) on the embedded world with the tiny backbone.
# The root keys (name, seed, ckpt_path, overwrite, threads, require_prepared) and `loss` (Eq. 5), `actions`
# (the action-token grid) and `optim` take their defaults and types from
# deepsight.schemas.TrainConfig: override them here or on the command line; a key it does
# not have, or a value of the wrong type, fails when the config is composed.
defaults:
  - train_schema
  - paths: default
  - data: embedded
  - model: tiny
  - world: dinov3
  - cot: adaptive
  - trainer: cpu
  - logger: default
  - callbacks: default
  - size: small  # smoke (seconds) | demo (make demo) | small (the laptop recipe) | paper (GPUs)
  - optional size_world: ${size}_${world}  # what a size changes in its world group's encoder
  - _self_

# The default recipe's trajectory loss: each action token against a Gaussian of sigma 1 m
# over the cells around its label (model.config.LossWeights; 0 = the paper's one-hot CE).
# A tiny model from scratch learns the lateral offset at turns only with these ordinal
# targets (dev10, seed 0: no route deviation at the three junction turns, against all
# three left with one-hot CE; see the README's closed-loop table).
loss:
  traj_sigma: 1.0

hydra:
  run:
    dir: ${paths.runs}/train/${name}/seed${seed}
  sweep:
    dir: ${paths.runs}/train
    subdir: ${name}/seed${seed}
  job:
    chdir: false
