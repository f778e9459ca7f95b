# @package _global_
# size=demo with world=dinov3: the DINO target encoder pretrained 100 steps, not 600.
world:
  encoder:
    pretrain: {steps: 100, warmup_steps: 10}
