# The embedded world (deepsight.sim.world.WorldConfig; keys must match it).
# Thresholds follow Bench2Drive / the CARLA leaderboard unless noted.
hz: 10.0  # agent steps per second (Bench2Drive's comfort script assumes 10 Hz logs)
substeps: 2  # physics steps per agent step (20 Hz, as CARLA)
max_steer_deg: 40.0  # front-wheel angle at steer = 1
throttle_accel: 3.2  # m/s^2 at full throttle from rest
brake_decel: 8.0  # m/s^2 at full brake
top_speed: 40.0  # m/s where throttle stops adding speed
rolling_decel: 0.15  # m/s^2 while moving
drag: 0.0004  # 1/m: deceleration drag * v^2
route_timeout_s: 200.0  # Bench2Drive: 4000 ticks at 20 Hz
blocked_s: 60.0  # Bench2Drive: blocked after 60 s below blocked_speed
blocked_speed: 0.1  # m/s
scenario_timeout_s: 60.0  # leaderboard: 180-240 s, which could never fire on these short routes
deviation_m: 30.0  # leaderboard InRouteTest
allowed_out_m: 1.3  # leaderboard OutsideRouteLanesTest ALLOWED_OUT_DISTANCE
stop_speed: 0.1  # m/s that counts as stopped at a stop sign (leaderboard)
stop_zone_m: 4.0  # m before a stop line where the stop must happen (leaderboard)
speed_checkpoints: 20  # efficiency messages per route (one per 1/20)
traffic_radius_m: 50.0  # surrounding traffic for the efficiency messages
moving_speed: 0.5  # m/s above which a vehicle counts as moving traffic
collision_repeat_s: 5.0  # the same object is not counted twice within this time
label_ahead_m: 40.0  # scene labels look this far ahead
label_behind_m: 30.0  # and this far behind
path_horizon_m: 120.0  # privileged intended paths given to the expert
scenario_params: {}  # {ScenarioType: {param: value or [lo, hi]}} overrides of scenario defaults
follower: {}  # TrajectoryFollower settings (deepsight.sim.controller.FollowerConfig)
