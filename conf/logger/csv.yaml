# The CSV log only (tests, quick runs): the default group without W&B.
defaults:
  - default
  - _self_
wandb: null
