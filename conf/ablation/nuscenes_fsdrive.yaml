# @package _global_
# tab:nuscenes_results, FSDrive* (VQ-VAE codes of five future frames) on nuScenes. The
# target frames are keyframes 0.5 s apart (nuScenes' 2 Hz: one keyframe per step), BEV
# drawn from the keyframes' boxes (nuScenes has no top-down camera); the tokenizer is
# pretrained on the same scenes. No text CoT: FSDrive's chain of thought is the predicted
# future frames themselves (its visual CoT), i.e. the world target.
defaults:
  - override /data: nuscenes
  - override /world: vae
  - override /cot: "off"
name: nuscenes_fsdrive
world:
  frames: 5
  source: annotations
  encoder:
    pretrain:
      clips: ${data.clips}
actions:
  waypoints: 6
