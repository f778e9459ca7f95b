# Lightning callbacks, each built with hydra.utils.instantiate. A ModelCheckpoint without a
# dirpath writes into <run>/checkpoints (last.ckpt is what deepsight.model.load_run reads);
# a progress bar is used only with trainer.enable_progress_bar. Add one with
# `+callbacks.NAME={_target_: ...}`, drop one with `~callbacks.NAME`. None of this changes
# what a run is (deepsight.runinfo.NEUTRAL_KEYS).
checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: null
  save_last: true
  save_top_k: 1
  monitor: val/l2_avg
  mode: min
  filename: best
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
progress_bar:
  _target_: lightning.pytorch.callbacks.TQDMProgressBar
  refresh_rate: 10  # TQDM, not Rich: Rich's bar misbehaves in cluster logs
