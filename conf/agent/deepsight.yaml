# A trained DeepSight run driving closed loop (deepsight.drive.DeepSightAgent):
#   python -m deepsight.evaluate agent=deepsight agent.run=runs/train/full/seed0 routes=dev10
# Everything about the model comes from the run's checkpoint, not from today's configs.
_target_: deepsight.drive.DeepSightAgent
run: ???            # a run folder (runs/train/<name>/seed<seed>) or a .ckpt
checkpoint: last    # last | best (best = lowest open-loop val L2, a proxy)
replan_hz: 2.0      # replans per second (10 Hz world steps: every 5th step)
threads: 1          # torch CPU threads per worker process (workers=2 on 2 cores)
constrained: true   # grammar-constrained greedy decoding
# +agent.cot=never|always forces the run's CoT span closed / open at every replan (default
# adaptive: the run decides), to see what its reasoning does to the plan; absent here so
# that evaluations without it keep their identity
# +agent.subcell=R reads each waypoint as the probability-weighted mean of the cells within
# R cells of the greedy token (ActionTokenizer.refine) instead of the cell centre: the grid's
# 0.5 m cells otherwise round a small lateral correction to 0; absent (0) for the same reason
# +agent.speed=auto|plan|head|min: what times the plan's path. Absent = auto: the run's
# target-speed head where it was trained with one (model.speed_head=true), else the plan's
# own waypoints; head|min force the head's speed (or the slower of head and plan); plan
# forces the waypoints. Absent here so that evaluations without it keep their identity
# (evaluate.json records what auto resolved to)
# +agent.hazard_brake=P: a run trained with the hazard head (model.hazard_head=true) holds at
# rest for any replan where one of its flags (agent ahead in the lane, red light) has
# probability >= P, a safety stop on its own perception; absent (off) for the same reason
# +agent.path=route (a diagnostic, not the paper's agent): drive the route's centre line
# (what constant speed follows) at the run's own speed (head or plan) instead of the plan's
# path, to split the score lost to where the plan goes from the score lost to when it
# brakes; absent (plan) for the same reason
# +agent.speed_quantile=Q: read the target-speed head's speed as the Q-quantile of its
# distribution instead of its expected value (a cautious readout where the head is torn
# between braking and going on; needs the head); absent (the mean) for the same reason
# +agent.creep=S: after S seconds at rest (< 0.1 m/s) with a plan that keeps the car there and
# no hazard flag raised, drive the plan's path at agent.creep_speed (1.5 m/s) for agent.creep_s
# (1.5 s), TransFuser's unblocking rule; 20 s outlasts all but 2 of the expert's 652 standstills
# after a pull-away in data/clips_x2 (p99 17.3 s); absent (off) for the same reason
