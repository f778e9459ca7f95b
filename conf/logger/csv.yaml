wandb:
  enabled: false
  project: deepsight
  group: null   # the sweep sets <table>-row<id>: a row's seeds and evaluations in one W&B group
  tags: []      # the sweep adds the table's name
  mode: disabled
csv: true
