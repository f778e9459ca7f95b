# A downloaded Bench2Drive set (mini / base / full): point clips at its clip folders.
# Bench2Drive clips lack the embedded extras (meta.json, bev_semantic, scene_labels):
# world.source=rgb_top_down needs world.bev.meters_per_pixel, and cot needs the chat annotator.
defaults:
  - embedded
  - _self_
name: bench2drive
clips: ${required:'data.clips=/path/to/bench2drive (a folder of downloaded Bench2Drive clips)'}
# Bench2Drive's theta is the compass heading (0 = north = CARLA -y), so yaw = theta - pi/2
# (see carla_garage's coordinate-system notes). Checked against real clips by the
# real-data issue; until then treat it as documented, not verified.
theta_offset: -1.5707963267948966
collect_if_missing: false
labels: future  # Bench2Drive clips have no expert_plan: the recorded future positions
