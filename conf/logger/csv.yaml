wandb:
  enabled: false
  project: deepsight
  mode: disabled
csv: true
