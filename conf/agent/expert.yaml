# The privileged rule-based expert ("our Think2Drive"), driven through the trajectory
# follower like any trajectory agent. Keys other than _target_ override ExpertConfig.
_target_: deepsight.sim.agents.ExpertAgent
