# A laptop / CI run of the tiny model. Keys are lightning.Trainer arguments.
accelerator: cpu
devices: 1
precision: 32-true
max_steps: 2000  # about one pass over the default 256 clips (18k samples) at batch 8
max_epochs: -1
val_check_interval: 500  # optimizer steps between validations (across epochs)
check_val_every_n_epoch: null
limit_val_batches: 1.0
num_sanity_val_steps: 0
log_every_n_steps: 10
gradient_clip_val: 1.0
accumulate_grad_batches: 1
enable_progress_bar: true
