"""What a scenario may do to the world and read from it: the builder API.

A scenario's `populate(w)` and `update(w)` get a `WorldBuilder`, never the engine: they add
vehicles, props, walkers, lights, stop signs and flows, schedule light phases, and read the
clock, the ego, the route and lanes. Everything else about the engine (highway-env's road,
the physics, the monitor) stays behind it, so a scenario cannot depend on it.

Actor ids: the ego is 1 (0 names the road edge in collision messages), then in the order
actors are added. Looks (body colour, blueprint) are drawn from the route's `look` stream,
so adding an actor never changes another draw.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from highway_env.road.lane import AbstractLane
from highway_env.road.road import LaneIndex

from deepsight.sim.rules import RuleLine
from deepsight.sim.scenarios.actors import SIZES, ActorInfo, Ego, Prop, Traffic, Walker
from deepsight.sim.scenarios.roads import RouteFrame, StopLineSpec
from deepsight.sim.state import (
    BARRIER,
    CAR,
    CAR_TYPES,
    CONE,
    EGO,
    EMERGENCY,
    STOP_SIGN,
    TRAFFIC_LIGHT,
    TRUCK,
    TYPE_IDS,
    WALKER,
)

if TYPE_CHECKING:
    from deepsight.sim.world import World

# Car body colours (BGR), drawn per actor from the route's seed.
PALETTE = ((40, 40, 200), (200, 80, 30), (220, 220, 220), (30, 30, 30), (60, 160, 60), (0, 200, 230),
           (140, 140, 140), (120, 60, 140), (30, 100, 180), (180, 170, 60))
FIXED_COLORS = {EMERGENCY: (235, 235, 235), WALKER: (60, 90, 150), CONE: (0, 120, 255),
                BARRIER: (0, 160, 255), TRAFFIC_LIGHT: (40, 40, 40), STOP_SIGN: (30, 30, 200),
                EGO: (20, 20, 160)}


class WorldBuilder:
    """The scenario's view of one route of the world (see the module docstring)."""

    def __init__(self, world: World, rng_look: np.random.Generator) -> None:
        self._w = world
        self._rng_look = rng_look
        self._next_id = 1

    # ------------------------------------------------------------------ reads
    @property
    def rng(self) -> np.random.Generator:
        """The route's world stream (scenario draws during the route)."""
        return self._w.rng

    @property
    def t(self) -> float:
        return self._w.t

    @property
    def ego(self) -> Ego:
        return self._w.ego

    @property
    def ego_speed(self) -> float:
        return self._w.ego_speed

    @property
    def ego_s(self) -> float:
        """Route progress of the ego's centre (metres, monotone; 0 before the first step)."""
        return self._w.ego_s

    @property
    def frame_route(self) -> RouteFrame:
        return self._w.frame_route

    @property
    def vehicles(self) -> list:
        """The vehicles on the road now, the ego included (a vehicle that left is not)."""
        return self._w.vehicles

    def lane(self, index: LaneIndex) -> AbstractLane:
        return self._w.road.network.get_lane(index)

    # ------------------------------------------------------------------ writes
    def new_id(self) -> int:
        self._next_id += 1
        return self._next_id - 1

    def info(self, kind: str, role: str, type_id: str | None = None, siren: bool = False,
             state: str = "") -> ActorInfo:
        """A new actor's identity and looks."""
        if kind == CAR:
            color = PALETTE[int(self._rng_look.integers(len(PALETTE)))]
            tid = type_id or CAR_TYPES[int(self._rng_look.integers(len(CAR_TYPES)))]
        else:
            color = FIXED_COLORS[kind] if kind in FIXED_COLORS else PALETTE[int(self._rng_look.integers(len(PALETTE)))]
            tid = type_id or TYPE_IDS.get(kind, "static.prop.mesh")
        info = ActorInfo(self.new_id(), kind, tid, color, SIZES[kind][2], state=state, siren=siren, role=role)
        k = self._w.weather.brightness
        info.tinted = tuple(min(255, max(0, round(c * k))) for c in color)
        return info

    def _role(self, role: str, actor: Any) -> None:
        if role:
            self._w.scenario.roles.setdefault(role, actor)

    def add_vehicle(self, lane: LaneIndex, s: float, speed: float, target_speed: float | None = None,
                    route: list[LaneIndex] | None = None, kind: str = CAR, role: str = "traffic",
                    lateral: float = 0.0, lane_change: bool = False, siren: bool = False,
                    type_id: str | None = None, priority: bool = False) -> Traffic:
        """A moving vehicle on network lane `lane` at `s` m; it follows `route` (lane
        indices; by default its lane and whatever follows) with IDM/MOBIL."""
        road = self._w.road
        ln = road.network.get_lane(lane)
        pos = ln.position(s, lateral)
        v = Traffic(road, pos, ln.heading_at(s), speed,
                    self.info(kind, role, type_id, siren=siren, state="dynamic"),
                    target_speed=target_speed if target_speed is not None else speed,
                    route=list(route) if route else [lane], enable_lane_change=lane_change,
                    lateral_offset=lateral)
        v.lane_index = v.target_lane_index = lane
        v.lane = ln
        v.priority = priority
        if priority:
            v.TIME_WANTED = 0.8  # dense flows: they keep 0.8 s behind each other
        v._prev_speed = speed
        v._accel = 0.0
        road.vehicles.append(v)
        self._role(role, v)
        return v

    def add_static(self, kind: str, position: np.ndarray, heading: float, role: str = "static",
                   solid: bool = True, type_id: str | None = None, siren: bool = False) -> Prop:
        """A static object: a parked/crashed vehicle (kind car/truck/emergency), a cone,
        a barrier."""
        state = "static" if kind in (CAR, TRUCK, EMERGENCY) else ""
        road = self._w.road
        p = Prop(road, np.asarray(position, float), heading,
                 self.info(kind, role, type_id, siren=siren, state=state), solid=solid)
        road.objects.append(p)
        self._role(role, p)
        return p

    def add_walker(self, path: np.ndarray, speed: float, role: str = "walker") -> Walker:
        path = np.asarray(path, float)
        heading = math.atan2(*(path[1] - path[0])[::-1]) if len(path) > 1 else 0.0
        road = self._w.road
        w = Walker(road, path[0], heading, self.info(WALKER, role), path=path, walk_speed=speed)
        road.objects.append(w)
        self._role(role, w)
        return w

    def add_light(self, spec: StopLineSpec, state: str) -> int:
        """A traffic light governing the lanes of `spec`, starting in `state`."""
        road, rules = self._w.road, self._w.rules
        pole = Prop(road, spec.pole, spec.heading, self.info(TRAFFIC_LIGHT, "light", state=state))
        road.objects.append(pole)
        rules.signals.initial[pole.info.id] = state
        rules.lines.append(RuleLine(spec, "light", pole.info.id))
        return pole.info.id

    def add_stop_sign(self, spec: StopLineSpec) -> int:
        road = self._w.road
        sign = Prop(road, spec.pole, spec.heading, self.info(STOP_SIGN, "stop_sign"))
        road.objects.append(sign)
        self._w.rules.lines.append(RuleLine(spec, "stop", sign.info.id))
        return sign.info.id

    def schedule_lights(self, t0: float, phases: list[tuple[float, dict[int, str]]]) -> None:
        """From t0 on, each (duration, {light id: state}) in turn; the last states then hold."""
        self._w.rules.signals.schedule(t0, phases)

    def add_flow(self, route: list[LaneIndex], speed: float, headways: list[float], start: float = 0.0,
                 s0: float = 0.0, kind: str = CAR, role: str = "flow", priority: bool = True) -> None:
        """Vehicles entering `route[0]` at `s0` m with the given time headways (seconds);
        with `priority` they do not brake for traffic crossing their lane."""
        self._w.flows.append({"route": list(route), "speed": speed, "headways": list(headways),
                              "next": start, "s0": s0, "kind": kind, "role": role, "priority": priority})

    def run_flows(self) -> None:
        """Spawn each flow's next vehicle when its time has come and its entry is clear."""
        w = self._w
        for f in w.flows:
            if not f["headways"] or w.t < f["next"]:
                continue
            spawn = self.lane(f["route"][0]).position(f["s0"], 0.0)
            clear = all(np.linalg.norm(v.position - spawn) > 12.0 for v in w.road.vehicles)
            if clear:
                self.add_vehicle(f["route"][0], f["s0"], f["speed"], route=f["route"], kind=f["kind"],
                                 role=f["role"], priority=f["priority"])
                f["next"] = w.t + f["headways"].pop(0)
