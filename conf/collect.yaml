# Clip collection: python -m deepsight.sim.collect [routes=train] [out=...] [workers=2] [max_routes=N]
# The expert drives every route of the set with all sensors; one Bench2Drive-layout clip
# per route (<Scenario>_Embedded_Route<id>_Weather<w>), finished clips are skipped
# (when made with the same driver, noise and gate; otherwise the route fails, naming why).
defaults:
  - paths: default
  - routes: train
  - sim: default
  - sensors: default
  - _self_

out: ${paths.clips}     # the clips folder
workers: 2              # processes (one route each at a time); 1 runs in this process
max_routes: null        # the first N routes, taken round-robin over scenario types
max_steps: null         # cap on steps per route (null: until the route ends)
jpeg_quality: 85        # Bench2Drive stores q20 at 1600x900; at 140x84 that is mostly artefacts
png_compression: 1      # bev_semantic PNGs (lossless at any level; 1 is fast)
# DAgger: a trained run (folder or .ckpt) drives and the expert labels every state it
# visits with its plan (anno `expert_plan`); null: the expert drives
driver: null
driver_agent: deepsight.drive.DeepSightAgent  # the agent class that loads and drives `driver`
driver_args: {}         # its keyword arguments, e.g. driver_args.speed=head (a run with model.speed_head)
# DAgger's gate (deepsight.sim.dagger.GateConfig): the expert takes over for takeover_s
# after the driver's infractions and after stall_s at rest where the expert would go
gate:
  enabled: true
  takeover_s: 3.0
  stall_s: 2.0
  stall_speed: 0.3
  go_m: 2.0
  stuck_s: 0.5          # at rest this long after a collision: the roll-out ends there
# DART-style noise on the executed control (deepsight.sim.noise.NoiseConfig); the label
# each frame keeps is the expert's plan (anno `expert_plan`), so the data show recoveries
noise:
  enabled: false
  rate_hz: 0.25         # episodes per second
  duration_s: [0.5, 1.5]
  steer: 0.12           # max |steer offset|
  longitudinal_prob: 0.4
  brake: 0.4
  throttle: 0.5
  warmup_s: 3.0         # the pull-away from rest stays clean
  seed: 0

hydra:
  job:
    chdir: false
  run:
    dir: ${paths.runs}/collect/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${paths.runs}/collect/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
