# @package _global_
# Sensitivity table (appendix, dev10): lambda_world = 2.0, with lambda_traj = lambda_cot = 1.
defaults:
  - override /world: dinov3
name: lambda_2
world:
  frames: 5
  view: bev
loss:
  world: 2.0
