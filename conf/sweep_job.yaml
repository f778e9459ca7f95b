# One job of a paper-table sweep (deepsight.sweep). Not run on its own: each sweeps/<table>.yaml
# starts with `defaults: [sweep_job, _self_]` and adds the table, its route sets and the grid:
#   python -m deepsight.sweep -m --config-dir sweeps --config-name world_model [size=smoke]
defaults:
  - paths: default
  # Every row trains at this size (conf/size/<size>.yaml, handed on as size=<size>); the
  # sweep takes its folders (paths) and its `sweep:` settings from the same file (the
  # training keys there are inert here).
  - size: small
  - _self_

table: null          # the sweep file's table (rows, columns, claims: deepsight.reports)
row: ???             # a row id of the table (the multirun grid sets it)
seed: 0
routes: [dev10]      # route sets every row is driven on (conf/routes/)
workers: 2           # closed-loop evaluation processes
train_overrides: []  # added to every row's training, e.g. [trainer.max_steps=200]
eval_overrides: []   # added to every evaluation
bench_args: []       # a benchmark table's arguments (python -m deepsight.bench.<table> ...)

# W&B: each row is a group (<table>-row<id>) holding its training runs (job type train,
# through the training logger) and its closed-loop summaries (job type eval, logged here)
wandb:
  enabled: true
  project: deepsight
  mode: ${oc.env:WANDB_MODE,offline}  # offline | online | disabled

hydra:
  callbacks:
    expected_time:  # prints what the sweep has left and its expected wall time, before the first job
      _target_: deepsight.sweep_plan.ExpectedTime
  job:
    chdir: false
  run:
    dir: ${paths.runs}/sweep/${table.name}/row${row}-seed${seed}
  sweep:
    dir: ${paths.runs}/sweep/${table.name}
    subdir: row${row}-seed${seed}
