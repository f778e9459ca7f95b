# @package _global_
# Table 4, ID 4: DINOv3 latent targets, five frames (t+0 .. t+2 s), BEV view.
# The paper's dev10 reference row (86.57 DS) is shared by Tables 4 and 5 and the lambda
# table, i.e. one configuration: this one, bev_view and lambda_1 are the same run.
defaults:
  - override /world: dinov3
name: dino_five
world:
  frames: 5
  view: bev
