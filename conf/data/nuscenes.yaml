# nuScenes open-loop planning (the paper's tab:nuscenes_results protocol):
#   python -m deepsight.train +ablation=nuscenes_vlm data.root=/path/to/nuscenes   (data=nuscenes, 6 waypoints)
# Read from the devkit's JSON tables under <root>/<version>/ and the keyframe JPEGs under
# <root>/samples/CAM_*/, without nuscenes-devkit (deepsight.data.nuscenes; docs/data_format.md,
# "nuScenes (open loop)"): each scene is a clip of its 2 Hz keyframes, nuScenes' right-handed
# frame turned into the workbench's (y -> -y, yaw -> -yaw), the command from the future's
# lateral offset (the benchmark's convention), the protocol's ego box (4.084 x 1.85 m, 0.5 m
# ahead). 6 waypoints over 3 s: actions.waypoints=6 must be given too (checked before training).
# Validation logs L2 and collision rates at 1, 2, 3 s in both conventions (ST-P3/VAD, UniAD).
# World targets: keyframes 0.5 s apart, BEV drawn from the boxes (world.source=annotations;
# +ablation=nuscenes_fsdrive | nuscenes_full); CoT from the chat annotator (cot.annotator=chat).
defaults:
  - embedded
  - _self_
name: nuscenes
root: ${required:'data.root=/path/to/nuscenes (the dataroot holding v1.0-mini/ and samples/)'}
version: v1.0-mini
clips: ${.root}/${.version}  # the version's tables folder: its scenes are the clips
format: nuscenes
# null: every scene of the version (validation: val_fraction of them); the devkit's lists
# train | val | mini_train | mini_val; or a protocol pair whose second list is validation:
# trainval (v1.0-trainval's 700 / 150 scenes, the planning benchmark) | mini (v1.0-mini's 8 / 2)
split: null
waypoints: 6
stride: 1  # every keyframe (they are 0.5 s apart already)
labels: future
collect_if_missing: false
# the embedded expert data's sample-weighting recipes (tuned on its 10 Hz closed-loop data): off
balance_standstill: false
keyframe_gain: 0.0
dense_brakes: false
