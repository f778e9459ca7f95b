# One GPU, bf16 mixed precision (the 3B model also wants model.gradient_checkpointing=true).
defaults:
  - cpu
  - _self_
accelerator: gpu
devices: 1
precision: bf16-mixed
max_steps: 20000
val_check_interval: 1000
