# The embedded world: keys, types, defaults and their reasons are deepsight.sim.world.WorldConfig
# (registered as `sim_schema`); thresholds follow Bench2Drive / the CARLA leaderboard unless
# noted there. Override here or on the command line, e.g. sim.blocked_s=30,
# sim.scenario_params={HardBreakRoute: {brake_at_s: 8}}, sim.follower={lookahead_m: 4}.
defaults:
  - sim_schema
  - _self_
