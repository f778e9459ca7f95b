# @package _global_
# Table 5, ID 2: DINOv3 targets of the future BEV frames (the reference configuration).
defaults:
  - override /world: dinov3
name: bev_view
world:
  frames: 5
  view: bev
