# Clips written by the embedded world (python -m deepsight.sim.collect), Bench2Drive layout.
name: embedded
clips: ${paths.clips}
cameras: [rgb_front, rgb_front_left, rgb_front_right, rgb_back, rgb_back_left, rgb_back_right]
history_camera: rgb_front
theta_offset: 0.0  # yaw = theta + offset; embedded clips store yaw itself
stride: 5  # a sample every 0.5 s (frames 0.1 s apart are near duplicates)
# Samples from frame 0, history before the route start repeating its first frame: the
# pull-away from rest is what the agent faces first (without it no sample shows it).
pad_history: true
# Trajectory labels: expert_plan (the expert's planned positions, anno `expert_plan`;
# on noisy frames the recovery) | future (the ego's recorded positions)
labels: expert_plan
# At rest, give pulling-away and waiting samples the same total weight (deepsight.data.balance):
# the recorded data mostly wait, and a cloned policy then never leaves a route start.
balance_standstill: true
# > 0: samples that constant velocity (the copycat) misses weigh 1 + gain x error / mean
# error (deepsight.data.balance.keyframe_weights; 0 = off)
keyframe_gain: 1.0
# true: also every frame between the every-`stride` samples whose label brakes
# (deepsight.data.label_stats.dense_keys): braking is rare (2-4 % of the expert's moving
# samples) and its distinct recorded states are otherwise used one in five
dense_brakes: false
val_fraction: 0.15  # of clips, stratified by scenario type
max_val_samples: 192
batch_size: 8
num_workers: 0
# When data.clips holds no clip, each collection below is run first
# (python -m deepsight.sim.collect with these overrides, out=${data.clips}): clean expert
# drives of 8 seeded routes per scenario type, then 8 more routes per type (other seeds)
# driven with DART noise on the executed control and labelled with the expert's plan,
# the recoveries a learner needs.
collect_if_missing: true
collect:
  - [routes=train, routes.generate.seeds_per_scenario=8, workers=2]
  - [routes=train, routes.generate.seeds_per_scenario=8, routes.generate.seed_start=200000,
     routes.generate.id_start=200000, noise.enabled=true, workers=2]
