"""The scenario base class: what a Bench2Drive scenario type says about the world.

A scenario is a small subclass (highway-env style) that says only what differs:

- `defaults`: its parameters in one dict; a value is fixed, or `U(lo, hi)` (uniform),
  `I(lo, hi)` (integer, inclusive) or `C(a, b, ...)` (choice), drawn from the route's seed;
- `build(b)`: the road (a `RoadBuilder`), the ego's route lanes and start;
- `populate(w)`: the actors (through the builder's `add_*` helpers, `deepsight.sim.builder`);
- `update(w)`: per-step triggers (a walker steps out, the lead brakes, a light turns red).

It also declares what the infraction tests need: `junction_s` (route metres of the
junction entry, for Traffic Signs), `window` (route metres where the scenario happens, for
the scenario timeout), `wrong_lane_ok` (route intervals where borrowing the opposite lane
is part of the task, as Bench2Drive switches its wrong-lane test off there) and `ev` (the
emergency vehicle the ego must yield to).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from highway_env.road.road import LaneIndex

from deepsight.sim.scenarios.roads import RoadBuilder

if TYPE_CHECKING:
    from deepsight.sim.builder import WorldBuilder


class ScenarioError(ValueError):
    """A scenario or its parameters are invalid; the message names them."""


@dataclass(frozen=True)
class U:
    """A uniform float parameter in [lo, hi]."""

    lo: float
    hi: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.lo, self.hi))


@dataclass(frozen=True)
class I:  # noqa: E742 - a short name reads well in the defaults tables
    """A uniform integer parameter in [lo, hi] (inclusive)."""

    lo: int
    hi: int

    def draw(self, rng: np.random.Generator) -> int:
        return int(rng.integers(self.lo, self.hi + 1))


class C:
    """A choice among values."""

    def __init__(self, *values: Any):
        self.values = values

    def draw(self, rng: np.random.Generator) -> Any:
        return self.values[int(rng.integers(len(self.values)))]


# Parameters every scenario has (a subclass's `defaults` override them).
BASE_DEFAULTS: dict[str, Any] = {
    "speed_limit": U(11.0, 13.5),  # m/s on ordinary roads (40-50 km/h)
    "ego_speed": 0.0,  # m/s at the start (CARLA routes start at rest)
    "density": U(0.0, 1.0),  # background traffic density, 0..1 (scenario-specific use)
}


class Scenario:
    """One Bench2Drive scenario type on an embedded road (subclasses fill the hooks)."""

    name: ClassVar[str] = ""
    ability: ClassVar[str] = ""  # the ability it is written for (informative)
    defaults: ClassVar[dict[str, Any]] = {}

    def __init__(self, params: dict[str, Any]):
        self.p = params
        self.route_lanes: list[LaneIndex] = []
        self.start_s = 5.0  # m into the first route lane
        self.end_trim = 25.0  # m of the last route lane left beyond the route's end
        self.junction_s: float | None = None
        self.window: tuple[float, float] | None = None
        self.wrong_lane_ok: list[tuple[float, float]] = []
        self.ev = None
        self.roles: dict[str, Any] = {}  # named actors, for triggers and tests

    @classmethod
    def parameters(cls) -> dict[str, Any]:
        return {**BASE_DEFAULTS, **cls.defaults}

    @classmethod
    def sample(cls, rng: np.random.Generator, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
        """Draw the parameters (in the defaults' order, so a seed always gives the same
        values); `overrides` fix a value or give a [lo, hi] range."""
        spec = cls.parameters()
        overrides = dict(overrides or {})
        unknown = sorted(set(overrides) - set(spec))
        if unknown:
            raise ScenarioError(f"{cls.name}: unknown scenario parameter(s) {unknown}; known: {sorted(spec)}")
        out = {}
        for key, value in spec.items():
            drawn = value.draw(rng) if hasattr(value, "draw") else value  # always draw: keeps the stream
            if key in overrides:
                ov = overrides[key]
                if isinstance(ov, list | tuple) and len(ov) == 2 and all(isinstance(x, int | float) for x in ov):
                    drawn = U(float(ov[0]), float(ov[1])).draw(rng)
                else:
                    drawn = ov
            out[key] = drawn
        return out

    # --- hooks -----------------------------------------------------------------------
    def build(self, b: RoadBuilder) -> None:
        raise NotImplementedError

    def populate(self, w: WorldBuilder) -> None:
        raise NotImplementedError

    def update(self, w: WorldBuilder) -> None:
        """Per-step triggers (called before traffic decides, at 10 Hz)."""

    # --- helpers for subclasses ---------------------------------------------------------
    @staticmethod
    def headways(rng: np.random.Generator, n: int, short: tuple[float, float], gap_every: int,
                 gap: tuple[float, float], platoon_s: float = 0.0,
                 platoon: tuple[float, float] = (1.6, 1.9)) -> list[float]:
        """Time headways of a flow: a dense platoon (`platoon` headways) for the first
        `platoon_s` seconds (it is passing when the ego arrives), then mostly `short` ones
        with a usable `gap` every `gap_every`-th."""
        out, t = [], 0.0
        while t < platoon_s:
            out.append(float(rng.uniform(*platoon)))
            t += out[-1]
        for k in range(n):
            lo, hi = gap if (k + 1) % gap_every == 0 else short
            out.append(float(rng.uniform(lo, hi)))
        return out

    def platoon_time(self, approach_m: float, flow_arm_m: float, flow_speed: float) -> float:
        """How long a flow must stay dense so that it is passing the junction when the ego
        (starting at rest about `approach_m` away) gets there, plus 4 s."""
        t_ego = approach_m / (0.75 * float(self.p["speed_limit"])) + 2.5
        return max(0.0, t_ego + 4.0 - flow_arm_m / flow_speed)
