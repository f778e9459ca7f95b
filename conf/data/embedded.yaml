# Clips written by the embedded world (python -m deepsight.sim.collect), Bench2Drive layout.
name: embedded
clips: ${paths.clips}
cameras: [rgb_front, rgb_front_left, rgb_front_right, rgb_back, rgb_back_left, rgb_back_right]
history_camera: rgb_front
theta_offset: 0.0  # yaw = theta + offset; embedded clips store yaw itself
stride: 5  # a sample every 0.5 s (frames 0.1 s apart are near duplicates)
val_fraction: 0.15  # of clips, stratified by scenario type
max_val_samples: 192
batch_size: 8
num_workers: 0
# When the clips folder is empty, collect it first (python -m deepsight.sim.collect with
# these overrides, out=${data.clips}): 8 seeded routes of every scenario type.
collect_if_missing: true
collect: [routes=train, routes.generate.seeds_per_scenario=8, workers=2]
