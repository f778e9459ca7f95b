# @package _global_
# Table 6, ID 4 (and Table 1 "DeepSight"): DINOv3 world model over five BEV frames plus
# adaptive CoT, lambda_world = 1.
defaults:
  - override /world: dinov3
  - override /cot: adaptive
name: full
world:
  frames: 5
  view: bev
loss:
  world: 1.0
