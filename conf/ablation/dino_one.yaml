# @package _global_
# Table 4 (closed loop, dev10), ID 2: DINOv3 latent targets, one future frame (t + 0.5 s, as
# FSDrive predicts a future frame, not the present one), BEV view.
defaults:
  - override /world: dinov3
name: dino_one
world:
  frames: 1
  start: 0.5
