# @package _global_
# tab:nuscenes_results, DeepSight (DINOv3 world model over five frames, adaptive CoT) on
# nuScenes. The target frames are keyframes 0.5 s apart (nuScenes' 2 Hz: one keyframe per
# step), BEV drawn from the keyframes' boxes (nuScenes has no top-down camera); the target
# encoder is pretrained on the same scenes. nuScenes has no privileged scene labels, so the
# CoT targets come from the chat annotator (an OpenAI-compatible VLM server at
# cot.chat.url, cot.chat.model; the paper used Qwen3-VL-235B), cached once per keyframe.
defaults:
  - override /data: nuscenes
  - override /world: dinov3
  - override /cot: adaptive
name: nuscenes_full
world:
  frames: 5
  view: bev
  source: annotations
  encoder:
    pretrain:
      clips: ${data.clips}
cot:
  annotator: chat
loss:
  world: 1.0
actions:
  waypoints: 6
