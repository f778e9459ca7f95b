"""Driving a trained run closed loop: live frames in the shape of a clip, and the agent.

    from deepsight.drive import DeepSightAgent, LiveFrames
    python -m deepsight.evaluate agent=deepsight agent.run=runs/train/full/seed0 routes=dev10

This layer sits above `deepsight.sim` (the world), `deepsight.data` (how samples are
built) and `deepsight.model` (the network): it only wires them together.
"""

from deepsight.drive.agent import DeepSightAgent
from deepsight.drive.live import LiveFrames, LiveVision

__all__ = ["DeepSightAgent", "LiveFrames", "LiveVision"]
