# python -m deepsight.train [+ablation=NAME] [trainer=cpu|gpu|ddp|fsdp] [key=value ...]
# Defaults are the full DeepSight configuration (DINOv3 world model over five BEV frames,
# adaptive CoT, lambda_world = 1) on the embedded world with the tiny backbone.
defaults:
  - paths: default
  - data: embedded
  - model: tiny
  - world: dinov3
  - cot: adaptive
  - trainer: cpu
  - logger: default
  - _self_

name: default  # each ablation file sets its own; runs land in runs/train/<name>/seed<seed>
seed: 0
ckpt_path: null  # last: resume this run's checkpoints/last.ckpt | a checkpoint path
overwrite: false  # a run dir with a finished results.json is not trained again unless true
threads: null  # torch CPU threads (null: torch's default)
loss:  # Eq. 5
  traj: 1.0
  cot: 1.0
  world: 1.0
  # > 0: action tokens learn a Gaussian of this many metres over the cells around the
  # label instead of the one-hot cell (model.config.LossWeights; 0 = the paper's CE)
  traj_sigma: 0.0
actions:  # deepsight.model.config.ActionTokenConfig
  scheme: grid  # grid (the paper's K cells) | pixel_offset (the released code's)
  x_min: -4.0
  x_max: 60.0
  y_min: -20.25  # 81 cells: one centred on y = 0, where most waypoints lie
  y_max: 20.25
  cell: 0.5
optim:
  lr: 3.0e-4
  weight_decay: 0.01
  warmup_steps: 50
  min_lr_ratio: 0.1

hydra:
  run:
    dir: ${paths.runs}/train/${name}/seed${seed}
  sweep:
    dir: ${paths.runs}/train
    subdir: ${name}/seed${seed}
  job:
    chdir: false
