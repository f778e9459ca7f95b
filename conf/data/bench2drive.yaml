# A downloaded Bench2Drive set (mini / base / full): point clips at its clip folders.
#   python -m deepsight.train data=bench2drive data.clips=/path/to/bench2drive/v1 [data.split_file=mini.txt]
# Read as Bench2Drive writes them (deepsight.data.bench2drive; docs/data_format.md, "Reading
# a downloaded Bench2Drive set"): CARLA's compass `theta` (0 = north = CARLA -y) turned
# into yaw once, by the reader (yaw = theta - pi/2, derived there; so no theta_offset
# here); NaN compasses take the previous valid heading; parked cars stand still; the
# ego's own box (element 0) is never an obstacle. All counted in the run record.
# Bench2Drive clips lack the embedded extras (meta.json, bev_semantic, scene_labels):
# world.source=rgb_top_down needs world.bev.meters_per_pixel (or world.source=annotations:
# BEV class maps drawn from the boxes), world targets need world.encoder.pretrain.clips
# pointed at the same folder (it defaults to paths.clips), and cot needs the chat annotator.
defaults:
  - embedded
  - _self_
name: bench2drive
clips: ${required:'data.clips=/path/to/bench2drive (a folder of downloaded Bench2Drive clips)'}
format: bench2drive
# Bench2Drive's mini (10 clips) / base (1000) lists: data.split_file=/path/list.txt (one clip
# name a line, or Bench2Drive's split JSON) picks them out of the folder; a listed clip that
# is absent is an error naming it (data.skip_missing_clips=true: skipped and counted).
split_file: null
# A missing or corrupt annotation or JPEG is an error naming the clip and frame;
# data.skip_bad_frames=true skips the samples that need one and counts them.
skip_bad_frames: false
collect_if_missing: false
labels: future  # Bench2Drive clips have no expert_plan: the recorded future positions (0.5 s apart)
