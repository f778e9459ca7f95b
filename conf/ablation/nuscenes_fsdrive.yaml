# @package _global_
# tab:nuscenes_results, FSDrive* (VQ-VAE codes of five future frames) on nuScenes. World
# targets on nuScenes' 2 Hz keyframes are not implemented yet: training stops before it
# starts, naming that (deepsight.prepare).
defaults:
  - override /data: nuscenes
  - override /world: vae
name: nuscenes_fsdrive
world:
  frames: 5
actions:
  waypoints: 6
