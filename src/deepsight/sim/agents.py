"""Agents the closed-loop runner can drive: the protocol and the built-in ones.

An agent says which sensor outputs it wants (`sensors`, names of
`deepsight.sim.sensors.SensorSuite`; empty for privileged agents), is reset per route with
the route and its static map, and maps each Observation to a Control or a Trajectory
(which the world's follower turns into control). Model agents of later issues implement
the same four members.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

from deepsight.config import from_dict
from deepsight.geometry import to_ego, to_world
from deepsight.sim.routes import RouteSpec
from deepsight.sim.scenarios.roads import RouteFrame
from deepsight.sim.state import Control, MapGeometry, Observation, Trajectory


@runtime_checkable
class Agent(Protocol):
    name: str
    sensors: set[str]

    def reset(self, route: RouteSpec, geometry: MapGeometry) -> None: ...

    def act(self, obs: Observation) -> Control | Trajectory: ...


class ExpertAgent:
    """The privileged rule-based expert ("our Think2Drive"), see `deepsight.sim.expert`."""

    name = "expert"

    def __init__(self, **overrides):
        from deepsight.sim.expert import Expert, ExpertConfig

        self.sensors: set[str] = set()
        self.expert = Expert(from_dict(ExpertConfig, overrides, "expert config"))

    def reset(self, route: RouteSpec, geometry: MapGeometry) -> None:
        self.expert.reset(route, geometry)

    def act(self, obs: Observation) -> Trajectory:
        return self.expert.plan(obs)

    @property
    def last_action(self) -> str:
        return self.expert.last_action


class RouteAhead:
    """The route's centre line ahead of the ego: points at given distances along it from
    the ego's projection, in the ego frame. The projection only moves forward (a window
    around the last one), so a route that passes near itself is not skipped ahead."""

    def __init__(self, route: np.ndarray):
        self.frame = RouteFrame(route)
        self.s = 0.0

    def points(self, obs: Observation, distances: np.ndarray) -> np.ndarray:
        """[N, 2] ego-frame points `distances` metres ahead along the route."""
        fr = self.frame
        s, _, _ = fr.project(np.array([obs.ego.x, obs.ego.y]), self.s - 5.0, self.s + 40.0)
        self.s = max(self.s, float(s[0]))
        pts = fr.poses(np.minimum(self.s + np.asarray(distances, float), fr.length + 30.0),
                       np.zeros(len(distances)))
        return to_ego(pts, obs.ego.x, obs.ego.y, obs.ego.yaw)


class ConstantSpeedAgent:
    """Follows the route's centre line at a constant speed and never brakes for anything:
    the baseline a real scenario must punish (collisions, red lights, stop signs)."""

    name = "constant_speed"

    def __init__(self, speed: float = 9.0, horizon: int = 4, dt: float = 0.5):
        if speed <= 0:
            raise ValueError(f"constant_speed: speed must be positive, got {speed}")
        self.speed, self.horizon, self.dt = float(speed), int(horizon), float(dt)
        self.sensors: set[str] = set()
        self.route: RouteAhead | None = None

    def reset(self, route: RouteSpec, geometry: MapGeometry) -> None:
        self.route = RouteAhead(geometry.route)

    def act(self, obs: Observation) -> Trajectory:
        ahead = self.speed * self.dt * np.arange(1, self.horizon + 1)
        return Trajectory(self.route.points(obs, ahead), self.dt)


class ScriptedAgent:
    """Calls `policy(obs, step)` each step: a hook for tests and quick experiments."""

    def __init__(self, policy: Callable[[Observation, int], Control | Trajectory], name: str = "scripted",
                 sensors: set[str] | None = None):
        self.policy = policy
        self.name = name
        self.sensors = set(sensors or ())
        self.step = 0
        self.route: RouteSpec | None = None
        self.geometry: MapGeometry | None = None

    def reset(self, route: RouteSpec, geometry: MapGeometry) -> None:
        self.step = 0
        self.route, self.geometry = route, geometry

    def act(self, obs: Observation) -> Control | Trajectory:
        out = self.policy(obs, self.step)
        self.step += 1
        return out


def resample(plan: np.ndarray, dt: float, elapsed: float, steps: int) -> np.ndarray:
    """Positions [steps, 2] at elapsed + dt, .. elapsed + steps*dt along a plan [N, 2] whose
    point k is at (k + 1) * dt (the origin at 0), extrapolated at the last segment's velocity."""
    pts = np.vstack([np.zeros((1, 2)), np.asarray(plan, float)])
    times = dt * np.arange(len(pts))
    want = elapsed + dt * np.arange(1, steps + 1)
    out = np.stack([np.interp(want, times, pts[:, i]) for i in range(2)], 1)
    late = want > times[-1]
    if late.any():
        v = (pts[-1] - pts[-2]) / dt
        out[late] = pts[-1] + v * (want[late] - times[-1])[:, None]
    return out


class HeldPlan:
    """A plan made at one replan, handed to the follower at every step until the next: the
    same plan re-sampled along time from the replan (0.5 .. 2.0 s after *now*) and
    expressed in the current ego frame, so the follower always gets positions `dt` apart
    starting at the ego, as the expert's own plans are."""

    def __init__(self, dt: float):
        self.dt = dt
        self.plan: np.ndarray | None = None  # [A, 2] ego frame at the replan
        self.pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.t = 0.0

    def set(self, plan: np.ndarray, obs: Observation) -> None:
        self.plan = np.asarray(plan, float)
        self.pose, self.t = (obs.ego.x, obs.ego.y, obs.ego.yaw), obs.t

    def now(self, obs: Observation) -> Trajectory:
        elapsed = obs.t - self.t
        if elapsed < 1e-9:
            return Trajectory(self.plan.copy(), self.dt)
        world = to_world(resample(self.plan, self.dt, elapsed, len(self.plan)), *self.pose)
        return Trajectory(to_ego(world, obs.ego.x, obs.ego.y, obs.ego.yaw), self.dt)
