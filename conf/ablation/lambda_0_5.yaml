# @package _global_
# Sensitivity table (appendix, dev10): lambda_world = 0.5, with lambda_traj = lambda_cot = 1.
defaults:
  - override /world: dinov3
name: lambda_0_5
world:
  frames: 5
  view: bev
loss:
  world: 0.5
