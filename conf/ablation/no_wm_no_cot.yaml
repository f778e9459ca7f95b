# @package _global_
# Table 6 (220 routes), ID 1: no world model, no adaptive CoT.
defaults:
  - override /world: none
  - override /cot: "off"
name: no_wm_no_cot
