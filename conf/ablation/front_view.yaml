# @package _global_
# Table 5, ID 1: DINOv3 targets of the future front-camera frames instead of BEV.
defaults:
  - override /world: dinov3
name: front_view
world:
  frames: 5
  view: front
