# W&B offline (sync later with `wandb sync <run>/wandb/offline-run-*`) plus CSV.
wandb:
  enabled: true
  project: deepsight
  mode: ${oc.env:WANDB_MODE,offline}  # offline | online | disabled; WANDB_MODE in the environment wins
csv: true
