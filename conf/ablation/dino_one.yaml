# @package _global_
# Table 4 (closed loop, dev10), ID 2: DINOv3 latent targets, one frame (t+0), BEV view.
defaults:
  - override /world: dinov3
name: dino_one
world:
  frames: 1
