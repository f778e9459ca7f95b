"""Who drives a DAgger roll-out step: the learner, or the expert taking over for a while.

A pure learner roll-out of a weak policy spends most of its frames in states no driver
reaches twice: pinned against the obstacle it hit, or standing at the route start for the
60 s until the route is called blocked. Labelled by the expert, those frames teach little
and weigh the data towards waiting. So, as in gated DAgger variants (SafeDAgger, Zhang &
Cho 2017; HG-DAgger, Kelly et al. 2019), the expert takes the wheel for `takeover_s` when
the learner

- commits an infraction (a collision, a red light or stop sign run, leaving the lanes), or
- stands still for `stall_s` while the expert's plan from that state moves on (`go_m`),

and then hands it back. Every frame keeps the expert's plan as its label either way, and
the clip records which frames the expert drove and why it took over (`GateStats`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from deepsight.config import ConfigError, from_dict

TRIGGERS = ("collisions_layout", "collisions_pedestrian", "collisions_vehicle", "red_light",
            "stop_infraction", "outside_route_lanes")


@dataclass(frozen=True)
class GateConfig:
    enabled: bool = True  # false: the learner drives every step (plain DAgger)
    takeover_s: float = 3.0  # how long the expert drives after a trigger
    stall_s: float = 2.0  # learner at rest this long while the expert would go -> takeover
    stall_speed: float = 0.3  # m/s: "at rest"
    go_m: float = 2.0  # the expert's plan ends beyond this (m ahead): "the expert would go"
    infractions: tuple[str, ...] = TRIGGERS  # monitor keys that trigger a takeover
    # at rest this long after a collision: the roll-out ends. Short: the frames pinned at
    # rest against what was hit look like a route start ("wait, static history, a car
    # ahead") and, at 5 s, stalled the next model at route starts (README, DAgger round 2)
    stuck_s: float = 0.5

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> GateConfig:
        cfg = from_dict(cls, d, "collect gate")
        unknown = sorted(set(cfg.infractions) - set(TRIGGERS))
        if unknown:
            raise ConfigError(f"collect gate.infractions: {unknown} are not takeover triggers; "
                              f"expected some of {list(TRIGGERS)}")
        for k in ("takeover_s", "stall_s", "stall_speed", "go_m", "stuck_s"):
            if getattr(cfg, k) < 0:
                raise ConfigError(f"collect gate.{k} must be >= 0, got {getattr(cfg, k)}")
        return cfg


@dataclass
class GateStats:
    takeovers: dict[str, int] = field(default_factory=dict)  # trigger -> count
    expert_steps: int = 0
    learner_steps: int = 0
    ended_stuck: bool = False  # the roll-out ended at rest after a collision

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class ExpertGate:
    """`expert_drives(t, speed, plan, events)` once per step, in step order."""

    def __init__(self, cfg: GateConfig):
        self.cfg = cfg
        self.stats = GateStats()
        self._until = -1.0  # the expert drives while t < _until
        self._still_since: float | None = None
        self._seen: dict[str, int] = {}
        self._collided_at: float | None = None
        self._rest_since: float | None = None

    @property
    def stuck(self) -> bool:
        """True once the ego has stood `stuck_s` after a collision (end the roll-out)."""
        return self.stats.ended_stuck

    def expert_drives(self, t: float, speed: float, plan: np.ndarray, events: Mapping[str, Sequence[Any]]) -> bool:
        """True when the expert executes this step. `plan`: the expert's waypoints [N, 2]
        from this state; `events`: the infraction monitor's messages so far, by key."""
        c = self.cfg
        new = [k for k in c.infractions if len(events.get(k, ())) > self._seen.get(k, 0)]
        self._seen = {k: len(events.get(k, ())) for k in c.infractions}
        if any(k.startswith("collisions") for k in new):
            self._collided_at = t
        self._rest_since = (self._rest_since if self._rest_since is not None else t) \
            if speed < c.stall_speed else None
        if c.enabled and self._collided_at is not None and self._rest_since is not None \
                and t - max(self._rest_since, self._collided_at) >= c.stuck_s - 1e-9:
            self.stats.ended_stuck = True
        still = speed < c.stall_speed and float(np.asarray(plan)[-1, 0]) > c.go_m
        self._still_since = (self._still_since if self._still_since is not None else t) if still else None
        if c.enabled and t >= self._until:
            reason = new[0] if new else None
            if reason is None and self._still_since is not None and t - self._still_since >= c.stall_s - 1e-9:
                reason = "stall"
            if reason is not None:
                self.stats.takeovers[reason] = self.stats.takeovers.get(reason, 0) + 1
                self._until = t + c.takeover_s
                self._still_since = None
        expert = c.enabled and t < self._until
        if expert:
            self.stats.expert_steps += 1
        else:
            self.stats.learner_steps += 1
        return expert
