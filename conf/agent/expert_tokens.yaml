# The privileged expert seen through the learned agent's interface (deepsight.drive.probe):
# its plans replanned at replan_hz, held in between, rounded to the action tokens' cells.
# What a perfect imitator of the labels would score; the gap to agent=expert is the
# interface's cost.
_target_: deepsight.drive.probe.TokenisedExpert
replan_hz: 2.0
quantize: true
actions: {}   # ActionTokenConfig overrides; {} = the training grid (0.5 m cells)
expert: {}    # ExpertConfig overrides
