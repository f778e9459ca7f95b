# @package _global_
# Table 6, ID 3 (and Table 1 "DeepSight w/o adaptive CoT"): world model, no CoT.
defaults:
  - override /world: dinov3
  - override /cot: "off"
name: wm_no_cot
world:
  frames: 5
  view: bev
