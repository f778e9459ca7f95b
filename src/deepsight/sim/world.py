"""The embedded driving world: highway-env roads and traffic behind our own interface.

    world = World(WorldConfig(), sensors=None)
    obs = world.reset(route)                 # seeded by route.seed: same seed, same run
    while not world.done:
        obs = world.step(agent.act(obs))     # Control or Trajectory, at 10 Hz
    world.record(), world.metric_info()      # Bench2Drive result record and comfort log

Agent steps are 10 Hz; physics runs `substeps` (default 2, i.e. CARLA's 20 Hz) highway-env
steps per agent step; traffic decides (IDM/MOBIL) once per agent step.

Control -> highway-env action (documented limits, `WorldConfig`):
- wheel angle = steer * max_steer (40 deg; highway-env's bicycle model, turning radius
  ~6.6 m at full lock); steering is instantaneous in highway-env, so the trajectory
  follower rate-limits it;
- acceleration = throttle * throttle_accel * (1 - v / top_speed) - brake * brake_decel
  - (rolling_decel + drag * v^2) while moving: 3.2 m/s^2 at full throttle from rest
  (2.4 m/s^2 at the follower's 0.75 cap), 8 m/s^2 at full brake, ~0.3 m/s^2 coasting
  at 13 m/s. No reverse.

Units written out (CARLA's, as Bench2Drive logs them): positions in metres, yaw in
radians in the records, `EgoDynamics.angular_velocity` and metric_info's
`angular_velocity` in deg/s and metric_info's `rotation` ([roll, pitch, yaw]) in degrees.

The world also computes each step's privileged scene labels (`Observation.scene_labels`:
scenario, cues, details; the collector adds `expert_action`) from state within
`label_ahead_m` ahead and `label_behind_m` behind.
"""

from __future__ import annotations

import math
import time
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from highway_env.road.lane import StraightLane
from highway_env.road.road import LaneIndex
from hydra.core.config_store import ConfigStore

from deepsight.config import schema_node
from deepsight.geometry import box_corners, wrap_angle
from deepsight.sim.routes import RouteSpec
from deepsight.sim.scenarios.actors import SIZES, ActorInfo, Ego, FastRoad, Prop, Traffic, Walker
from deepsight.sim.scenarios.roads import (
    LaneMap,
    LaneMeta,
    RoadBuilder,
    RouteFrame,
    StopLineSpec,
    lane_id,
)
from deepsight.sim.state import (
    BARRIER,
    CAR,
    CONE,
    EGO,
    EMERGENCY,
    STOP_SIGN,
    TRAFFIC_LIGHT,
    TRUCK,
    WALKER,
    Actor,
    Control,
    EgoDynamics,
    Lane,
    MapGeometry,
    Observation,
    RoutePoints,
    Snapshot,
    StopLine,
    Trajectory,
)
from deepsight.sim.weather import make_weather

# CARLA RoadOption ids
VOID, LEFT, RIGHT, STRAIGHT, LANEFOLLOW, CHANGELEFT, CHANGERIGHT = -1, 1, 2, 3, 4, 5, 6

# Blueprint names used in records and messages (CARLA's, so messages read like Bench2Drive's).
CAR_TYPES = ("vehicle.lincoln.mkz_2020", "vehicle.audi.tt", "vehicle.mini.cooper_s_2021",
             "vehicle.ford.mustang", "vehicle.nissan.patrol_2021", "vehicle.mercedes.coupe_2020",
             "vehicle.chevrolet.impala", "vehicle.dodge.charger_2020", "vehicle.tesla.model3")
TYPE_IDS = {
    EGO: "vehicle.lincoln.mkz_2020", TRUCK: "vehicle.carlamotors.carlacola",
    WALKER: "walker.pedestrian.0001", CONE: "static.prop.constructioncone",
    BARRIER: "static.prop.trafficwarning", TRAFFIC_LIGHT: "traffic.traffic_light", STOP_SIGN: "traffic.stop",
}
EMERGENCY_TYPES = {"ambulance": "vehicle.ford.ambulance", "firetruck": "vehicle.carlamotors.firetruck",
                   "police": "vehicle.dodge.charger_police_2020"}
# Car body colours (BGR), drawn per actor from the route's seed.
PALETTE = ((40, 40, 200), (200, 80, 30), (220, 220, 220), (30, 30, 30), (60, 160, 60), (0, 200, 230),
           (140, 140, 140), (120, 60, 140), (30, 100, 180), (180, 170, 60))
FIXED_COLORS = {EMERGENCY: (235, 235, 235), WALKER: (60, 90, 150), CONE: (0, 120, 255),
                BARRIER: (0, 160, 255), TRAFFIC_LIGHT: (40, 40, 40), STOP_SIGN: (30, 30, 200),
                EGO: (20, 20, 160)}


@dataclass
class WorldConfig:
    """Simulation and evaluation settings: the `sim` group's structured config (`sim_schema`,
    registered below), so conf/sim/*.yaml hold only overrides and `sim.hz=fast` fails when
    the config is composed."""

    hz: float = 10.0  # agent steps per second (Bench2Drive's comfort script assumes 10 Hz logs)
    substeps: int = 2  # physics steps per agent step (20 Hz, as CARLA)
    max_steer_deg: float = 40.0
    throttle_accel: float = 3.2  # m/s^2 at full throttle from rest
    brake_decel: float = 8.0  # m/s^2 at full brake
    top_speed: float = 40.0  # m/s, where throttle stops adding speed
    rolling_decel: float = 0.15  # m/s^2 while moving
    drag: float = 4e-4  # 1/m (deceleration drag * v^2)
    # Bench2Drive's limits: 4000 ticks at 20 Hz per route; blocked after 60 s below 0.1 m/s.
    route_timeout_s: float = 200.0
    blocked_s: float = 60.0
    blocked_speed: float = 0.1
    # Leaderboard scenarios allow 180-240 s before "timed out a scenario"; on these short
    # routes that could never fire before the route timeout, so it is shorter here.
    scenario_timeout_s: float = 60.0
    deviation_m: float = 30.0  # leaderboard's InRouteTest distance
    allowed_out_m: float = 1.3  # leaderboard's OutsideRouteLanesTest ALLOWED_OUT_DISTANCE
    stop_speed: float = 0.1  # m/s that counts as stopped at a stop sign (leaderboard)
    stop_zone_m: float = 4.0  # m before a stop line where the stop must happen (leaderboard)
    speed_checkpoints: int = 20  # efficiency messages per route (one per 1/20)
    traffic_radius_m: float = 50.0  # "surrounding traffic" for the efficiency messages
    moving_speed: float = 0.5  # m/s above which a vehicle counts as moving traffic
    collision_repeat_s: float = 5.0  # the same actor is not counted twice within this time
    label_ahead_m: float = 40.0
    label_behind_m: float = 30.0
    path_horizon_m: float = 120.0  # privileged paths given to the expert
    scenario_params: dict = field(default_factory=dict)  # {scenario type: {param: value}}
    follower: dict = field(default_factory=dict)  # FollowerConfig overrides

    @classmethod
    def from_dict(cls, d: dict | None, where: str = "sim config") -> WorldConfig:
        d = dict(d or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"{where}: unknown world setting(s) {unknown}; known: {sorted(known)}")
        for k in ("scenario_params", "follower"):
            if k in d and d[k] is not None:
                d[k] = _plain(d[k])
        return cls(**d)

    @property
    def dt(self) -> float:
        return 1.0 / self.hz


def _plain(x: Any) -> Any:
    """OmegaConf containers -> plain dicts/lists."""
    if hasattr(x, "items"):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple) or type(x).__name__ == "ListConfig":
        return [_plain(v) for v in x]
    return x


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


class World:
    """One route at a time of the embedded world (see the module docstring)."""

    def __init__(self, cfg: WorldConfig | None = None, sensors: Any = None):
        from deepsight.sim.controller import FollowerConfig, TrajectoryFollower

        self.cfg = cfg or WorldConfig()
        self.sensors = sensors
        self.follower = TrajectoryFollower(FollowerConfig.from_dict(self.cfg.follower))
        self.route: RouteSpec | None = None
        self.scenario = None
        self.monitor = None
        self.done = True
        self.status = "Started"

    # ------------------------------------------------------------------ reset
    def reset(self, route: RouteSpec, render: Iterable[str] = ()) -> Observation:
        """Build route `route` (deterministically from its seed) and return the first
        observation; `render` names the sensor outputs the agent wants each step."""
        from deepsight.sim.infractions import InfractionMonitor
        from deepsight.sim.scenarios import get_scenario

        t_wall = time.perf_counter()
        self.route = route
        self.monitor = None
        self.render_names = tuple(render)
        if self.render_names and self.sensors is None:
            raise ValueError(f"the agent wants sensors {list(self.render_names)} but the world has no SensorSuite")
        cls = get_scenario(route.scenario)
        seq = np.random.SeedSequence([int(route.seed), zlib.crc32(route.scenario.encode())])
        rng_params, rng_road, rng_look, rng_world = (np.random.default_rng(s) for s in seq.spawn(4))
        params = cls.sample(rng_params, self.cfg.scenario_params.get(route.scenario))
        self.scenario = sc = cls(params)
        self.rng = rng_world
        self._rng_look = rng_look
        self.weather = make_weather(route.weather)
        self.t = 0.0
        self.frame = 0
        self._next_id = 1  # the ego is 1; 0 names the road edge in collision messages
        self.signals = Signals()
        self.rule_lines: list[RuleLine] = []
        self.flows: list[dict] = []

        b = RoadBuilder(speed_limit=float(params["speed_limit"]))
        sc.build(b)
        if not sc.route_lanes:
            raise ValueError(f"{route.scenario}: build() set no route lanes")
        self.builder = b
        net_lanes = [(k, b.net.get_lane(k), b.meta[k]) for k in b.net.lanes_dict()]
        self.lane_meta: dict[LaneIndex, LaneMeta] = {k: m for k, _, m in net_lanes}
        self.net_map = LaneMap.from_lanes(net_lanes)
        strips = [(("strip", i), lane, m) for i, (lane, m) in enumerate(b.strips)]
        self.surface = LaneMap.from_lanes(net_lanes + strips, [j.box for j in b.junctions])
        self.road = FastRoad(b.net, rng_road, self.net_map, rules=self)
        self._dense: dict[LaneIndex, tuple[np.ndarray, np.ndarray]] = {}
        self._build_route(b)

        # the ego at the route start
        start, heading = self.frame_route.pose(0.0)
        self.ego = Ego(self.road, start, heading, float(params["ego_speed"]), self._info(EGO, "ego"))
        self.road.vehicles.append(self.ego)
        self._states = self.signals.states(0.0)
        sc.populate(self)
        self._states = self.signals.states(0.0)
        for rl in self.rule_lines:
            if any(ln in self.route_lane_set for ln in rl.spec.lanes):
                rl.route_s = float(self.frame_route.project((rl.spec.a + rl.spec.b) / 2)[0][0])
        self._prev_pos = self.ego.position.copy()
        self._prev_step_pos = self.ego.position.copy()
        self.edge_contact = False
        self.follower.reset()
        self._prev_heading = self.ego.heading
        self._prev_vel = self.ego.velocity.copy()
        self.ego_speed = float(self.ego.speed)
        self.dynamics = EgoDynamics()
        self.control = Control()
        self._geometry = self._make_geometry()
        if self.sensors is not None and self.render_names:
            self.sensors.reset(self._geometry, self.weather)
        self.monitor = InfractionMonitor(self)
        self.done = False
        self.status = "Started"
        self._wall = time.perf_counter() - t_wall
        self._metric_log: dict[str, dict] = {}
        return self._observe()

    def _build_route(self, b: RoadBuilder) -> None:
        sc = self.scenario
        pts, limits, cmds = [], [], []
        n_lanes = len(sc.route_lanes)
        for i, idx in enumerate(sc.route_lanes):
            lane = b.net.get_lane(idx)
            s0 = sc.start_s if i == 0 else 0.0
            s1 = lane.length - (sc.end_trim if i == n_lanes - 1 else 0.0)
            if s1 <= s0:
                raise ValueError(f"{sc.name}: route lane {idx} is too short for the route")
            n = max(1, math.ceil((s1 - s0) / 1.0))
            ss = np.linspace(s0, s1, n + 1)
            if i < n_lanes - 1:
                ss = ss[:-1]
            meta = b.meta[idx]
            cmd = LANEFOLLOW
            if meta.junction:
                cmd = STRAIGHT if type(lane) is StraightLane else (RIGHT if getattr(lane, "clockwise", True) else LEFT)
            for s in ss:
                pts.append(lane.position(float(s), 0.0))
                limits.append(lane.speed_limit)
                cmds.append(cmd)
        self.frame_route = RouteFrame(np.array(pts))
        self.route_limits = np.array(limits, float)
        self.route_cmds = np.array(cmds, int)
        self.route_lane_set = set(sc.route_lanes)
        # the leaderboard's plan: points where the command changes, and every 25 m
        keep, last_s = [0], 0.0
        for k in range(1, len(pts)):
            if cmds[k] != cmds[k - 1] or self.frame_route.s[k] - last_s >= 25.0:
                keep.append(k)
                last_s = self.frame_route.s[k]
        if keep[-1] != len(pts) - 1:
            keep.append(len(pts) - 1)
        self.plan_idx = np.array(keep)

    # ------------------------------------------------------------------ scenario helpers
    def new_id(self) -> int:
        self._next_id += 1
        return self._next_id - 1

    def _info(self, kind: str, role: str, type_id: str | None = None, siren: bool = False,
              state: str = "") -> ActorInfo:
        if kind == CAR:
            color = PALETTE[int(self._rng_look.integers(len(PALETTE)))]
            tid = type_id or CAR_TYPES[int(self._rng_look.integers(len(CAR_TYPES)))]
        else:
            color = FIXED_COLORS[kind] if kind in FIXED_COLORS else PALETTE[int(self._rng_look.integers(len(PALETTE)))]
            tid = type_id or TYPE_IDS.get(kind, "static.prop.mesh")
        info = ActorInfo(self.new_id(), kind, tid, color, SIZES[kind][2], state=state, siren=siren, role=role)
        info.tinted = self._tint(color)
        return info

    def add_vehicle(self, lane: LaneIndex, s: float, speed: float, target_speed: float | None = None,
                    route: list[LaneIndex] | None = None, kind: str = CAR, role: str = "traffic",
                    lateral: float = 0.0, lane_change: bool = False, siren: bool = False,
                    type_id: str | None = None, priority: bool = False) -> Traffic:
        """A moving vehicle on network lane `lane` at `s` m; it follows `route` (lane
        indices; by default its lane and whatever follows) with IDM/MOBIL."""
        ln = self.road.network.get_lane(lane)
        pos = ln.position(s, lateral)
        v = Traffic(self.road, pos, ln.heading_at(s), speed,
                    self._info(kind, role, type_id, siren=siren, state="dynamic"),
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
        self.road.vehicles.append(v)
        if role:
            self.scenario.roles.setdefault(role, v)
        return v

    def add_static(self, kind: str, position: np.ndarray, heading: float, role: str = "static",
                   solid: bool = True, type_id: str | None = None, siren: bool = False) -> Prop:
        """A static object: a parked/crashed vehicle (kind car/truck/emergency), a cone,
        a barrier."""
        state = "static" if kind in (CAR, TRUCK, EMERGENCY) else ""
        p = Prop(self.road, np.asarray(position, float), heading,
                 self._info(kind, role, type_id, siren=siren, state=state), solid=solid)
        self.road.objects.append(p)
        if role:
            self.scenario.roles.setdefault(role, p)
        return p

    def add_walker(self, path: np.ndarray, speed: float, role: str = "walker") -> Walker:
        path = np.asarray(path, float)
        heading = math.atan2(*(path[1] - path[0])[::-1]) if len(path) > 1 else 0.0
        w = Walker(self.road, path[0], heading, self._info(WALKER, role), path=path, walk_speed=speed)
        self.road.objects.append(w)
        if role:
            self.scenario.roles.setdefault(role, w)
        return w

    def add_light(self, spec: StopLineSpec, state: str) -> int:
        """A traffic light governing the lanes of `spec`, starting in `state`."""
        pole = Prop(self.road, spec.pole, spec.heading, self._info(TRAFFIC_LIGHT, "light", state=state))
        self.road.objects.append(pole)
        self.signals.initial[pole.info.id] = state
        self.rule_lines.append(RuleLine(spec, "light", pole.info.id))
        return pole.info.id

    def add_stop_sign(self, spec: StopLineSpec) -> int:
        sign = Prop(self.road, spec.pole, spec.heading, self._info(STOP_SIGN, "stop_sign"))
        self.road.objects.append(sign)
        self.rule_lines.append(RuleLine(spec, "stop", sign.info.id))
        return sign.info.id

    def add_flow(self, route: list[LaneIndex], speed: float, headways: list[float], start: float = 0.0,
                 s0: float = 0.0, kind: str = CAR, role: str = "flow", priority: bool = True) -> None:
        """Vehicles entering `route[0]` at `s0` m with the given time headways (seconds);
        with `priority` they do not brake for traffic crossing their lane."""
        self.flows.append({"route": list(route), "speed": speed, "headways": list(headways),
                           "next": start, "s0": s0, "kind": kind, "role": role, "priority": priority})

    @property
    def ego_s(self) -> float:
        """Route progress of the ego's centre (metres, monotone; 0 before the first step)."""
        return self.monitor.route_s if self.monitor is not None else 0.0

    # ------------------------------------------------------------------ traffic rules
    def light_state(self, light_id: int) -> str:
        return self._states.get(light_id, "green")

    def stop_gap(self, v: Traffic) -> float | None:
        """Metres from an NPC's front bumper to where it must stop (red/yellow light, an
        unserved stop sign), or None (the FastRoad calls this for IDM)."""
        for rl in self.rule_lines:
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
                    v.stop_timer += self.cfg.dt
                    if v.stop_timer >= 1.0:
                        v.stopped_for.add(rl.actor_id)
                        v.stop_timer = 0.0
                        continue
                return gap
        return None

    # ------------------------------------------------------------------ step
    def step(self, action: Control | Trajectory) -> Observation:
        if self.done:
            raise RuntimeError("the route is over: call reset()")
        t_wall = time.perf_counter()
        cfg = self.cfg
        if isinstance(action, Trajectory):
            control = self.follower.control(action, self.ego_speed)
        elif isinstance(action, Control):
            control = action
        else:
            raise TypeError(f"an action must be a Control or a Trajectory, got {type(action).__name__}")
        control = Control(float(np.clip(control.throttle, 0, 1)), float(np.clip(control.steer, -1, 1)),
                          float(np.clip(control.brake, 0, 1)))
        self.control = control
        self._states = self.signals.states(self.t)
        self.scenario.update(self)
        self._run_flows()
        self.road.act()
        self._prev_step_pos = self.ego.position.copy()
        self.ego.touched.clear()
        dt = cfg.dt / cfg.substeps
        for _ in range(cfg.substeps):
            v = self.ego.speed
            acc = control.throttle * cfg.throttle_accel * max(0.0, 1.0 - v / cfg.top_speed) \
                - control.brake * cfg.brake_decel
            if v > 0.01:
                acc -= cfg.rolling_decel + cfg.drag * v * v
            self.ego.act({"steering": control.steer * math.radians(cfg.max_steer_deg), "acceleration": acc})
            self.road.step(dt)
            self.t += dt
            self._states = self.signals.states(self.t)
        self.t = round(self.t, 9)
        self.frame += 1
        self._road_edge()
        self.road.vehicles = [v for v in self.road.vehicles if not getattr(v, "finished", False)]
        self._measure()
        self.monitor.update(self)
        if self.monitor.failure or self.monitor.completed:
            self.done = True
            self.status = self.monitor.status()
        self._log_metric()
        self._wall += time.perf_counter() - t_wall
        return self._observe()

    def _road_edge(self) -> None:
        """The road edge (beyond shoulders and sidewalks) is a wall: the ego is put back
        where it was this step and stops; the monitor records a layout collision."""
        e = self.ego
        corners = box_corners(e.position[0], e.position[1], e.heading, e.LENGTH, e.WIDTH)
        self.edge_contact = not all(self.surface.on_surface(c) for c in corners)
        if self.edge_contact:
            e.position = self._prev_step_pos.copy()
            e.speed = 0.0

    def _run_flows(self) -> None:
        for f in self.flows:
            if not f["headways"] or self.t < f["next"]:
                continue
            lane = self.road.network.get_lane(f["route"][0])
            spawn = lane.position(f["s0"], 0.0)
            clear = all(np.linalg.norm(v.position - spawn) > 12.0 for v in self.road.vehicles)
            if clear:
                self.add_vehicle(f["route"][0], f["s0"], f["speed"], route=f["route"], kind=f["kind"],
                                 role=f["role"], priority=f["priority"])
                f["next"] = self.t + f["headways"].pop(0)

    def _measure(self) -> None:
        dt = self.cfg.dt
        e = self.ego
        vel = (e.position - self._prev_pos) / dt
        fwd = np.array([math.cos(e.heading), math.sin(e.heading)])
        self.ego_speed = max(0.0, float(np.dot(vel, fwd)))
        acc = (vel - self._prev_vel) / dt
        yaw_rate = wrap_angle(e.heading - self._prev_heading) / dt
        self.dynamics = EgoDynamics(
            acceleration=(float(acc[0]), float(acc[1]), 0.0),
            angular_velocity=(0.0, 0.0, math.degrees(yaw_rate)),
            throttle=self.control.throttle, steer=self.control.steer, brake=self.control.brake)
        self._prev_pos, self._prev_vel, self._prev_heading = e.position.copy(), vel, e.heading
        for v in self.road.vehicles:
            if isinstance(v, Traffic):
                v._accel = (v.speed - v._prev_speed) / dt
                v._prev_speed = v.speed

    def _log_metric(self) -> None:
        e = self.ego
        c, s = math.cos(e.heading), math.sin(e.heading)
        self._metric_log[str(len(self._metric_log))] = {
            "acceleration": list(self.dynamics.acceleration),
            "angular_velocity": list(self.dynamics.angular_velocity),  # deg/s, as CARLA
            "forward_vector": [c, s, 0.0],
            "right_vector": [-s, c, 0.0],
            "location": [float(e.position[0]), float(e.position[1]), 0.0],
            "rotation": [0.0, 0.0, math.degrees(wrap_angle(e.heading))],  # [roll, pitch, yaw] degrees
        }

    # ------------------------------------------------------------------ outputs
    @property
    def geometry(self) -> MapGeometry:
        return self._geometry

    def record(self) -> dict:
        """The route's Bench2Drive result record (valid once `done`)."""
        from deepsight.sim.records import build_record

        return build_record(self)

    def metric_info(self) -> dict:
        """Per-step comfort log keyed "0", "1", ... (Bench2Drive's metric_info.json)."""
        return self._metric_log

    def finish(self, status: str = "Failed") -> None:
        """Stop the route early (e.g. the runner's step cap): no infraction is added."""
        self.done = True
        self.monitor.finalize(self)
        self.status = self.monitor.status(stopped=status)

    def _tint(self, color: tuple[int, int, int]) -> tuple[int, int, int]:
        k = self.weather.brightness
        return tuple(min(255, max(0, round(c * k))) for c in color)

    def _actor(self, obj, speed: float | None = None) -> Actor:
        info: ActorInfo = obj.info
        state = info.state
        if info.kind == TRAFFIC_LIGHT:
            state = self.light_state(info.id)
        elif isinstance(obj, Traffic) and obj.crashed:
            state = "static"
        return Actor(
            id=info.id, kind=info.kind, x=float(obj.position[0]), y=float(obj.position[1]),
            yaw=wrap_angle(obj.heading), length=float(obj.LENGTH), width=float(obj.WIDTH), height=info.height,
            speed=float(obj.speed if speed is None else speed), color=info.tinted, state=state,
            siren=info.siren, affects_ego=info.id in self._ego_rules,
            type_id=info.type_id, lane_id=lane_id(obj.lane_index) if isinstance(obj, Traffic | Ego) else "",
            accel=float(getattr(obj, "_accel", 0.0)))

    def snapshot(self) -> Snapshot:
        """Every object at this step (`actors` excludes the ego)."""
        self._ego_rules = {rl.actor_id for rl in self.rule_lines if rl.route_s is not None}
        ego = self._actor(self.ego, speed=self.ego_speed)
        actors = []
        near = self.cfg.path_horizon_m + 40.0
        for v in self.road.vehicles:
            if v is self.ego:
                continue
            a = self._actor(v)
            if not v.crashed and np.linalg.norm(v.position - self.ego.position) < near:
                a.path = self._vehicle_path(v)
            actors.append(a)
        for o in self.road.objects:
            a = self._actor(o)
            if isinstance(o, Walker) and o.walking and not o.knocked:
                a.path = o.remaining_path()
            actors.append(a)
        return Snapshot(frame=self.frame, t=self.t, ego=ego, actors=actors, lights=dict(self.signals.states(self.t)))

    def _dense_lane(self, idx: LaneIndex) -> tuple[np.ndarray, np.ndarray]:
        if idx not in self._dense:
            lane = self.road.network.get_lane(idx)
            s = np.arange(0.0, lane.length + 1e-9, 2.0)
            if s[-1] < lane.length - 1e-6:
                s = np.append(s, lane.length)
            pts = np.array([lane.position(float(x), 0.0) for x in s])
            self._dense[idx] = (s, pts)
        return self._dense[idx]

    def _vehicle_path(self, v: Traffic) -> np.ndarray:
        """The lanes v will drive next (its target lane, then its route), with its lateral
        offset, up to `path_horizon_m` ahead: [K, 2]."""
        net = self.road.network
        idx = v.target_lane_index
        lane = net.get_lane(idx)
        s_here = lane.local_coordinates(v.position)[0]
        out = [v.position.copy()]
        left = self.cfg.path_horizon_m
        route = [r for r in (v.route or [])]
        first = True
        while left > 0 and idx is not None:
            s, pts = self._dense_lane(idx)
            lane = net.get_lane(idx)
            m = s > (s_here if first else -1.0)
            seg_s, seg = s[m], pts[m]
            if v.lateral_offset and len(seg):
                hd = np.array([lane.heading_at(float(x)) for x in seg_s])
                seg = seg + v.lateral_offset * np.stack([-np.sin(hd), np.cos(hd)], 1)
            out.extend(seg)
            left -= (lane.length - (s_here if first else 0.0))
            first = False
            nxt = None
            idx = self.road.next_forward(idx, route) if nxt is None else nxt
        return np.array(out)

    def _make_geometry(self) -> MapGeometry:
        b = self.builder
        lanes = []
        for idx, lane in b.net.lanes_dict().items():
            m = b.meta[idx]
            lanes.append(Lane(id=lane_id(idx), centre=self._dense_lane(idx)[1], width=lane.width_at(0),
                              left_marking=m.left_marking, right_marking=m.right_marking, kind=m.kind,
                              on_route=idx in self.route_lane_set, speed_limit=lane.speed_limit, junction=m.junction))
        for i, (lane, m) in enumerate(b.strips):
            s = np.linspace(0, lane.length, max(2, math.ceil(lane.length / 2.0) + 1))
            lanes.append(Lane(id=f"{m.kind}:{i}", centre=np.array([lane.position(float(x), 0) for x in s]),
                              width=lane.width_at(0), left_marking="none", right_marking="none", kind=m.kind,
                              speed_limit=0.0))
        for k, j in enumerate(b.junctions):
            c, u = j.center, (j.box[0] - j.box[1]) / np.linalg.norm(j.box[0] - j.box[1])
            lanes.append(Lane(id=f"junction:{k}", centre=np.array([c - u * j.half, c + u * j.half]),
                              width=2 * j.half, left_marking="none", right_marking="none", kind="driving",
                              junction=True))
        stops = [StopLine(tuple(map(float, rl.spec.a)), tuple(map(float, rl.spec.b)), rl.kind,
                          rl.actor_id if rl.kind == "light" else None) for rl in self.rule_lines]
        return MapGeometry(lanes=lanes, stop_lines=stops, route=self.frame_route.points.copy(),
                           town=self.route.town, route_speed_limit=self.route_limits.copy(),
                           route_command=self.route_cmds.copy())

    def _route_points(self) -> RoutePoints:
        s_ego = self.monitor.route_s
        fr = self.frame_route
        ps = fr.s[self.plan_idx]
        near_k = int(np.searchsorted(ps, s_ego + 4.0))
        near_k = min(near_k, len(ps) - 1)
        far_k = min(int(np.searchsorted(ps, s_ego + 50.0)), len(ps) - 1)
        nxt = min(near_k + 1, len(ps) - 1)
        pi = self.plan_idx
        return RoutePoints(
            target=tuple(map(float, fr.points[pi[near_k]])), near=tuple(map(float, fr.points[pi[near_k]])),
            command_near=int(self.route_cmds[pi[near_k]]), far=tuple(map(float, fr.points[pi[far_k]])),
            command_far=int(self.route_cmds[pi[far_k]]), next_command=int(self.route_cmds[pi[nxt]]),
            completion=float(min(1.0, s_ego / fr.length)))

    def _observe(self) -> Observation:
        self._states = self.signals.states(self.t)
        snap = self.snapshot()
        images = {}
        if self.sensors is not None and self.render_names:
            images = self.sensors.render(snap, self.render_names)
        return Observation(frame=self.frame, t=self.t, ego=snap.ego, dynamics=self.dynamics,
                           route=self._route_points(), snapshot=snap, images=images,
                           scene_labels=scene_labels(self, snap))


# ---------------------------------------------------------------------- scene labels
def _where(ds: float, r: float) -> str:
    if abs(r) < 2.5:
        return "ahead" if ds >= 0 else "behind"
    if ds < -3.0:
        return "behind"
    return "right" if r > 0 else "left"


def scene_labels(w: World, snap: Snapshot) -> dict:
    """Privileged cues (docs/data_format.md names) within label_ahead_m / label_behind_m.

    `details[cue] = {"position": ahead|behind|left|right, "distance": m}` for the nearest
    instance of each cue, plus the ego's speed and the speed limit."""
    cfg = w.cfg
    fr = w.frame_route
    s_ego = w.monitor.s_live
    half_len = w.ego.LENGTH / 2
    ahead, behind = cfg.label_ahead_m, cfg.label_behind_m
    i = fr.index_at(s_ego)
    found: dict[str, tuple[float, str]] = {}

    def cue(name: str, dist: float, pos: str) -> None:
        if name not in found or dist < found[name][0]:
            found[name] = (dist, pos)

    actors = snap.actors
    if actors:
        pts = np.array([[a.x, a.y] for a in actors])
        ss, rr, _ = fr.project(pts, s_ego - 40.0, s_ego + 80.0)
        half_lane = 1.75
        for a, s, r in zip(actors, ss, rr, strict=True):
            ds = float(s - s_ego)
            if not (-behind <= ds <= ahead + half_len) or abs(r) > 15:
                continue
            dist = float(math.hypot(a.x - snap.ego.x, a.y - snap.ego.y))
            pos = _where(ds, float(r))
            h_route = fr.pose(float(s))[1]
            rel = a.yaw - h_route
            in_lane = abs(r) < half_lane + a.width / 2
            ahead_of_ego = ds > 0
            moving = a.speed > 0.5
            if a.kind == EMERGENCY and a.siren:
                cue("emergency_vehicle", dist, pos)
            if a.kind in (CONE, BARRIER) and ahead_of_ego and abs(r) < 6:
                cue("construction_zone", dist, pos)
            static = (a.kind in (CAR, TRUCK, EMERGENCY) and a.state == "static") or a.kind in (CONE, BARRIER)
            if a.kind in (CAR, TRUCK, EMERGENCY) and a.state == "static" and ahead_of_ego and abs(r) < 4.5:
                cue("parked_obstacle", dist, pos)
            if static and ahead_of_ego and in_lane:
                cue("blocked_lane", dist, "ahead")
            if a.kind in (CAR, TRUCK, EMERGENCY) and moving and ahead_of_ego and math.cos(rel) < -0.5 and abs(r) < 9:
                cue("oncoming_traffic", dist, pos)
            if a.kind == WALKER and a.path is not None and moving and ds > -half_len and abs(r) < 9:
                cue("walker_crossing", dist, pos)
            if a.kind in (CAR, TRUCK, EMERGENCY) and a.state != "static" and math.cos(rel) > 0.5:
                if in_lane and ahead_of_ego and a.accel < -2.0 and ds < ahead:
                    cue("lead_vehicle_braking", dist, "ahead")
                if not in_lane and a.path is not None and len(a.path) > 1:
                    # its intended path enters the ego's lane: within 25 m of it from a
                    # parallel lane on a plain road, a cut-in; otherwise (a converging lane,
                    # a junction) merging traffic
                    path = a.path
                    ps, pr, _ = fr.project(path, s_ego - 40.0, s_ego + 80.0)
                    enter = np.nonzero((np.abs(pr) < 1.2) & (ps > s_ego - behind) & (ps < s_ego + ahead))[0]
                    if len(enter):
                        along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
                        k = int(enter[0])
                        # a lane change: the path leaves its heading sideways by a metre
                        # within 15 m (a lane-following path runs straight on)
                        j = min(int(np.searchsorted(along, 15.0)), len(path) - 1)
                        off = path[j] - path[0]
                        side = abs(-math.sin(a.yaw) * off[0] + math.cos(a.yaw) * off[1])
                        plain = all(int(w.route_cmds[fr.index_at(x)]) == LANEFOLLOW for x in (s_ego, float(s)))
                        if plain and side > 1.0 and along[k] < 25.0 and -3.0 < ds < 30.0:
                            cue("cut_in", dist, pos)
                        elif moving:
                            cue("merging_traffic", dist, pos)
    for rl in w.rule_lines:
        if rl.route_s is None:
            continue
        d = rl.route_s - (s_ego + half_len)
        if -half_len <= d <= ahead:
            if rl.kind == "stop":
                if not w.monitor.stops[rl.actor_id]["done"]:
                    cue("stop_sign", max(d, 0.0), "ahead")
            else:
                state = w.light_state(rl.actor_id)
                cue(f"{state}_light", max(d, 0.0), "ahead")
    k0, k1 = i, min(len(w.route_cmds), fr.index_at(s_ego + ahead) + 1)
    junction = np.nonzero(np.isin(w.route_cmds[k0:k1], (LEFT, RIGHT, STRAIGHT)))[0]
    if len(junction):
        cue("junction", float(fr.s[k0 + junction[0]] - s_ego), "ahead")
    order = ("emergency_vehicle", "construction_zone", "parked_obstacle", "blocked_lane", "oncoming_traffic",
             "stop_sign", "red_light", "yellow_light", "green_light", "walker_crossing",
             "lead_vehicle_braking", "cut_in", "merging_traffic", "junction")
    cues = [c for c in order if c in found]
    details: dict = {c: {"position": found[c][1], "distance": round(found[c][0], 1)} for c in cues}
    details["ego_speed"] = round(w.ego_speed, 2)
    details["speed_limit"] = float(w.route_limits[min(i, len(w.route_limits) - 1)])
    return {"scenario": w.route.scenario, "cues": cues, "details": details}


ConfigStore.instance().store(group="sim", name="sim_schema", node=schema_node(WorldConfig))
