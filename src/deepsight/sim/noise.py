"""DART-style noise on the expert's executed control, for collecting recovery data.

Behaviour cloning only sees the states the expert visits; a learner that drifts a little
meets states the data never showed (Ross et al., 2011). DART (Laskey et al., CoRL 2017)
perturbs the *executed* control while the expert drives and keeps the expert's *plan* as
the label, so the data show how to get back: off the lane centre, too slow, too fast.

Noise comes in episodes: when none is active, one starts with probability `rate_hz * dt`
per step and lasts `duration_s` (drawn uniformly), adding a constant steer offset and,
with probability `longitudinal_prob`, a brake or throttle pulse. Nothing is perturbed
for the first `warmup_s` (the pull-away from rest is shown clean) and no new episode
starts while the expert decides to stop or wait, so the recorded stops stay clean.
Seeded per route: the same route gives the same noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deepsight.config import from_dict
from deepsight.sim.state import Control

QUIET_ACTIONS = ("stop", "wait_gap", "yield_emergency")  # no new episode during these decisions


@dataclass
class NoiseConfig:
    enabled: bool = False
    rate_hz: float = 0.25  # episodes started per second (when none is active)
    duration_s: tuple[float, float] = (0.5, 1.5)
    steer: float = 0.12  # max |steer offset| of an episode (drawn uniformly in +-steer)
    longitudinal_prob: float = 0.4  # share of episodes that also push the speed
    brake: float = 0.4  # brake of a slowing episode
    throttle: float = 0.5  # throttle of a speeding episode
    warmup_s: float = 3.0
    seed: int = 0  # mixed with the route seed

    @classmethod
    def from_dict(cls, d: dict | None) -> NoiseConfig:
        cfg = from_dict(cls, d, "collect noise")
        cfg.duration_s = tuple(float(x) for x in cfg.duration_s)
        return cfg


class DartNoise:
    """`perturb(control, expert_action, t)` -> the control to execute (see module doc)."""

    def __init__(self, cfg: NoiseConfig, route_seed: int, dt: float = 0.1):
        self.cfg, self.dt = cfg, dt
        self.rng = np.random.default_rng([int(route_seed), int(cfg.seed), 0xDA27])
        self.left = 0.0  # seconds of the current episode still to run
        self.steer = 0.0
        self.pedal = 0.0  # > 0 throttle, < 0 brake
        self.episodes = 0
        self.steps_perturbed = 0

    def perturb(self, control: Control, expert_action: str, t: float) -> Control:
        c = self.cfg
        if not c.enabled:
            return control
        if self.left <= 0.0:
            if t < c.warmup_s or expert_action in QUIET_ACTIONS or self.rng.random() >= c.rate_hz * self.dt:
                return control
            self.left = float(self.rng.uniform(*c.duration_s))
            self.steer = float(self.rng.uniform(-c.steer, c.steer))
            self.pedal = 0.0
            if self.rng.random() < c.longitudinal_prob:
                self.pedal = c.throttle if self.rng.random() < 0.5 else -c.brake
            self.episodes += 1
        self.left -= self.dt
        self.steps_perturbed += 1
        steer = float(np.clip(control.steer + self.steer, -1.0, 1.0))
        if self.pedal > 0:
            return Control(throttle=max(control.throttle, self.pedal), steer=steer, brake=0.0)
        if self.pedal < 0:
            return Control(throttle=0.0, steer=steer, brake=max(control.brake, -self.pedal))
        return Control(control.throttle, steer, control.brake)
