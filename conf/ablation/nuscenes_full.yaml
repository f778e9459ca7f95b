# @package _global_
# tab:nuscenes_results, DeepSight (DINOv3 world model over five frames, adaptive CoT) on
# nuScenes. World targets on nuScenes' 2 Hz keyframes are not implemented yet: training
# stops before it starts, naming that (deepsight.prepare).
defaults:
  - override /data: nuscenes
  - override /world: dinov3
  - override /cot: adaptive
name: nuscenes_full
world:
  frames: 5
  view: bev
loss:
  world: 1.0
actions:
  waypoints: 6
