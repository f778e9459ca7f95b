# Baseline: follows the route's centre line at a constant speed and never brakes.
_target_: deepsight.sim.agents.ConstantSpeedAgent
speed: 9.0   # m/s
