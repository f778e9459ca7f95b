"""Traffic rules of the embedded world: light phases and the stop lines they govern.

The world advances the clock (`TrafficRules.at`); the traffic's IDM asks `stop_gap` where a
vehicle must stop (the `FastRoad` calls it); the infraction monitor and the scene labels
read `lines` and `light_state`. Scenarios add lights and signs through the builder.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from deepsight.sim.scenarios.roads import StopLineSpec

if TYPE_CHECKING:
    from deepsight.sim.scenarios.actors import Traffic


class Signals:
    """Traffic-light states over time: initial states, then planned phase changes."""

    def __init__(self) -> None:
        self.initial: dict[int, str] = {}
        self.plan: list[tuple[float, dict[int, str]]] = []

    def schedule(self, t0: float, phases: list[tuple[float, dict[int, str]]]) -> None:
        """From t0 on, each (duration, states) in turn; the last states then hold."""
        t = t0
        for duration, states in phases:
            self.plan.append((t, states))
            t += duration

    def states(self, t: float) -> dict[int, str]:
        out = dict(self.initial)
        for start, states in self.plan:
            if t >= start - 1e-9:
                out.update(states)
        return out


@dataclass
class RuleLine:
    """A stop line in the world: who it governs and where it crosses the ego's route."""

    spec: StopLineSpec
    kind: str  # light | stop
    actor_id: int  # the light or the sign
    route_s: float | None = None  # route metres of the line (None: not on the ego's route)


class TrafficRules:
    """The lights' phases and every stop line; `dt` is the agent step (a vehicle serves a
    stop sign after standing at it for 1 s)."""

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.signals = Signals()
        self.lines: list[RuleLine] = []
        self.states: dict[int, str] = {}

    def at(self, t: float) -> dict[int, str]:
        """Set the clock: the light states from now on (and return them)."""
        self.states = self.signals.states(t)
        return self.states

    def light_state(self, light_id: int) -> str:
        return self.states.get(light_id, "green")

    def on_route_ids(self) -> set[int]:
        """The lights and signs whose line crosses the ego's route."""
        return {rl.actor_id for rl in self.lines if rl.route_s is not None}

    def stop_gap(self, v: Traffic) -> float | None:
        """Metres from an NPC's front bumper to where it must stop (red/yellow light, an
        unserved stop sign), or None (the FastRoad calls this for IDM)."""
        for rl in self.lines:
            if v.lane_index not in rl.spec.lanes:
                continue
            lane = v.lane
            front = lane.local_coordinates(v.position)[0] + v.LENGTH / 2
            gap = lane.length - 1.5 - front
            if gap < -0.5:
                continue
            if rl.kind == "light":
                state = self.light_state(rl.actor_id)
                if state == "red" or (state == "yellow" and gap > v.speed ** 2 / 8.0):
                    return gap
            elif rl.actor_id not in v.stopped_for:
                if v.speed < 0.1 and gap < 3.0:
                    v.stop_timer += self.dt
                    if v.stop_timer >= 1.0:
                        v.stopped_for.add(rl.actor_id)
                        v.stop_timer = 0.0
                        continue
                return gap
        return None
