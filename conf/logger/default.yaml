# Lightning loggers, each built with hydra.utils.instantiate; train.py gives every one the
# run folder (save_dir), and W&B also the run's name (<name>-seed<seed>) and its resolved
# config. Drop one with `~logger.wandb`, add one with `+logger.NAME={_target_: ...}`.
# None of this changes what a run is (deepsight.runinfo.NEUTRAL_KEYS).
csv:
  _target_: lightning.pytorch.loggers.CSVLogger
  name: csv      # <run>/csv/metrics.csv
  version: ""
wandb:
  # W&B offline by default (sync later with `wandb sync <run>/wandb/offline-run-*`)
  _target_: lightning.pytorch.loggers.WandbLogger
  project: deepsight
  group: null    # the sweep sets <table>-row<id>: a row's seeds and evaluations in one W&B group
  tags: []       # the sweep adds the table's name
  job_type: train
  mode: ${oc.env:WANDB_MODE,offline}  # offline | online | disabled; WANDB_MODE in the environment wins
