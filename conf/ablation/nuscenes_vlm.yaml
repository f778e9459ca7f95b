# @package _global_
# tab:nuscenes_results, the plain VLM on nuScenes open loop (6 waypoints over 3 s): the
# baseline's model (no world queries, no CoT) on data=nuscenes. Its own name, so its runs
# never share a folder with the embedded world's baseline.
defaults:
  - override /data: nuscenes
  - override /world: none
  - override /cot: "off"
name: nuscenes_vlm
actions:
  waypoints: 6
