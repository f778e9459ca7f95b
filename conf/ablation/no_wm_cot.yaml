# @package _global_
# Table 6, ID 2: adaptive CoT without the world model.
defaults:
  - override /world: none
  - override /cot: adaptive
name: no_wm_cot
