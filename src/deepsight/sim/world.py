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

This module is the engine (reset, step, what an agent observes). Its parts, one job each:
the scenario's builder API (`builder.py`: actors, lights, flows; a scenario never sees the
engine), traffic rules and light phases (`rules.py`), the infraction monitor
(`infractions.py`) and the result record (`records.py`), which read the engine's public
state (`vehicles`, `objects`, `rules`, `prev_step_pos`, `wall_s`, `monitor`), and the
privileged scene labels of each step (`scene_labels.py`: `Observation.scene_labels`, from
state within `label_ahead_m` ahead and `label_behind_m` behind; the collector adds
`expert_action`). None of them imports this module at run time.
"""

from __future__ import annotations

import math
import time
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from highway_env.road.lane import StraightLane
from highway_env.road.road import LaneIndex
from hydra.core.config_store import ConfigStore

from deepsight.config import from_dict, schema_node
from deepsight.conventions import LANEFOLLOW, LEFT, RIGHT, STRAIGHT
from deepsight.geometry import box_corners, wrap_angle
from deepsight.sim.builder import WorldBuilder
from deepsight.sim.controller import FollowerConfig, TrajectoryFollower
from deepsight.sim.infractions import InfractionMonitor
from deepsight.sim.records import build_record
from deepsight.sim.routes import RouteSpec
from deepsight.sim.rules import TrafficRules
from deepsight.sim.scenarios import get_scenario
from deepsight.sim.scenarios.actors import ActorInfo, Ego, FastRoad, Traffic, Walker
from deepsight.sim.scenarios.roads import LaneMap, LaneMeta, RoadBuilder, RouteFrame, lane_id
from deepsight.sim.scene_labels import scene_labels
from deepsight.sim.state import (
    EGO,
    TRAFFIC_LIGHT,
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

    @property
    def dt(self) -> float:
        return 1.0 / self.hz


class World:
    """One route at a time of the embedded world (see the module docstring)."""

    def __init__(self, cfg: WorldConfig | None = None, sensors: Any = None):
        self.cfg = cfg or WorldConfig()
        self.sensors = sensors
        self.follower = TrajectoryFollower(from_dict(FollowerConfig, self.cfg.follower, "follower config"))
        self.route: RouteSpec | None = None
        self.scenario = None
        self.monitor = None
        self.done = True
        self.status = "Started"

    # ------------------------------------------------------------------ reset
    def reset(self, route: RouteSpec, render: Iterable[str] = ()) -> Observation:
        """Build route `route` (deterministically from its seed) and return the first
        observation; `render` names the sensor outputs the agent wants each step."""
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
        self.weather = make_weather(route.weather)
        self.t = 0.0
        self.frame = 0
        self.rules = TrafficRules(self.cfg.dt)
        self.flows: list[dict] = []
        self.build = WorldBuilder(self, rng_look)  # what the scenario adds and reads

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
        self.road = FastRoad(b.net, rng_road, self.net_map, rules=self.rules)
        self._dense: dict[LaneIndex, tuple[np.ndarray, np.ndarray]] = {}
        self._build_route(b)

        # the ego at the route start
        start, heading = self.frame_route.pose(0.0)
        self.ego = Ego(self.road, start, heading, float(params["ego_speed"]), self.build.info(EGO, "ego"))
        self.road.vehicles.append(self.ego)
        self.rules.at(0.0)
        sc.populate(self.build)
        self.rules.at(0.0)
        for rl in self.rules.lines:
            if any(ln in self.route_lane_set for ln in rl.spec.lanes):
                rl.route_s = float(self.frame_route.project((rl.spec.a + rl.spec.b) / 2)[0][0])
        self._prev_pos = self.ego.position.copy()
        self.prev_step_pos = self.ego.position.copy()  # where the ego was before this step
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
        self.wall_s = time.perf_counter() - t_wall  # engine time spent on this route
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

    # ------------------------------------------------------------------ public state
    @property
    def vehicles(self) -> list:
        """The vehicles on the road now, the ego included."""
        return self.road.vehicles

    @property
    def objects(self) -> list:
        """Props, walkers, lights and signs."""
        return self.road.objects

    @property
    def ego_s(self) -> float:
        """Route progress of the ego's centre (metres, monotone; 0 before the first step)."""
        return self.monitor.route_s if self.monitor is not None else 0.0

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
        self.rules.at(self.t)
        self.scenario.update(self.build)
        self.build.run_flows()
        self.road.act()
        self.prev_step_pos = self.ego.position.copy()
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
            self.rules.at(self.t)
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
        self.wall_s += time.perf_counter() - t_wall
        return self._observe()

    def _road_edge(self) -> None:
        """The road edge (beyond shoulders and sidewalks) is a wall: the ego is put back
        where it was this step and stops; the monitor records a layout collision."""
        e = self.ego
        corners = box_corners(e.position[0], e.position[1], e.heading, e.LENGTH, e.WIDTH)
        self.edge_contact = not all(self.surface.on_surface(c) for c in corners)
        if self.edge_contact:
            e.position = self.prev_step_pos.copy()
            e.speed = 0.0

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
        return build_record(self)

    def metric_info(self) -> dict:
        """Per-step comfort log keyed "0", "1", ... (Bench2Drive's metric_info.json)."""
        return self._metric_log

    def finish(self, status: str = "Failed") -> None:
        """Stop the route early (e.g. the runner's step cap): no infraction is added."""
        self.done = True
        self.monitor.finalize(self)
        self.status = self.monitor.status(stopped=status)

    def _actor(self, obj, speed: float | None = None) -> Actor:
        info: ActorInfo = obj.info
        state = info.state
        if info.kind == TRAFFIC_LIGHT:
            state = self.rules.light_state(info.id)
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
        self._ego_rules = self.rules.on_route_ids()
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
        return Snapshot(frame=self.frame, t=self.t, ego=ego, actors=actors, lights=dict(self.rules.signals.states(self.t)))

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
                          rl.actor_id if rl.kind == "light" else None) for rl in self.rules.lines]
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
        self.rules.at(self.t)
        snap = self.snapshot()
        images = {}
        if self.sensors is not None and self.render_names:
            images = self.sensors.render(snap, self.render_names)
        return Observation(frame=self.frame, t=self.t, ego=snap.ego, dynamics=self.dynamics,
                           route=self._route_points(), snapshot=snap, images=images,
                           scene_labels=scene_labels(self, snap))


ConfigStore.instance().store(group="sim", name="sim_schema", node=schema_node(WorldConfig))
