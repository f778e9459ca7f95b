# @package _global_
# Table 8's baseline: the same VLM and inputs mapped straight to the trajectory, with no
# world queries and no CoT (the latency reference). Same model as Table 6 ID 1.
defaults:
  - override /world: none
  - override /cot: "off"
name: baseline
