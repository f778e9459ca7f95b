# W&B offline (sync later with `wandb sync <run>/wandb/offline-run-*`) plus CSV.
wandb:
  enabled: true
  project: deepsight
  group: null   # the sweep sets <table>-row<id>: a row's seeds and evaluations in one W&B group
  tags: []      # the sweep adds the table's name
  mode: ${oc.env:WANDB_MODE,offline}  # offline | online | disabled; WANDB_MODE in the environment wins
csv: true
