"""A trained DeepSight run as a CARLA leaderboard-2.0 agent, for the Bench2Drive closed loop.

    # in the Bench2Drive leaderboard (CARLA 0.9.15 server running):
    python leaderboard/scripts/run_evaluation.py --agent src/deepsight/agents/bench2drive_agent.py \
        --agent-config runs/train/full/seed0 --routes bench2drive220.xml ...

The agent is the embedded closed loop's own (`deepsight.drive.DeepSightAgent`: the same
run loader, live frames, sample builder, replanning and held plan); this module only turns
the leaderboard's sensor data into the `Observation` that agent reads, and the plan back
into a `carla.VehicleControl` with the same trajectory follower:

- pose: GNSS (lat, lon) -> CARLA world metres through CARLA's own Mercator geo-reference
  (`gps_to_world`, the inverse of the simulator's location-to-GNSS; `lat_ref`/`lon_ref`
  are the town's OpenDRIVE geoReference, 0/0 in CARLA's towns), yaw from the IMU
  compass (`compass_to_yaw`: 0 = north = CARLA -y, so yaw = compass - pi/2; a NaN compass,
  which CARLA gives now and then, keeps the last yaw and is counted);
- speed from the speedometer, acceleration from the IMU (ego frame, rotated to world);
- route: the global plan's world coordinates and RoadOptions (`set_global_plan`), the
  near target at 4 m and the far command point at 50 m ahead of the ego's progress, as
  the embedded world gives them;
- cameras: Bench2Drive's six (`RIG`, 1600 x 900), BGRA -> RGB; the live frames apply the
  run's JPEG round trip.

The leaderboard ticks at 20 Hz; the model's frames are 10 Hz, so every other tick is a
frame and the tick between repeats its control. Every tick's ego state is logged (as
Bench2Drive's agents log it) and
`destroy()` writes `metric_info.json` (Bench2Drive's per-step comfort log: acceleration,
angular_velocity in deg/s, forward_vector, right_vector, location, rotation) into
`$SAVE_PATH` (or the conf's `save_path`), where `python -m deepsight.metrics` reads it for
Comfortness.

`AutonomousAgent` is the leaderboard's base class when the leaderboard is importable (it
is not a pip package); otherwise a minimal stand-in with the same surface, so the agent
imports, builds and is tested without it.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import carla
import numpy as np
import yaml

from deepsight.atomic import write_json_atomic
from deepsight.config import from_dict
from deepsight.drive.agent import DeepSightAgent
from deepsight.geometry import compass_to_yaw
from deepsight.sim.controller import FollowerConfig, TrajectoryFollower
from deepsight.sim.scenarios.roads import RouteFrame
from deepsight.sim.state import EGO, Actor, EgoDynamics, Observation, RoutePoints, Snapshot

try:  # the leaderboard's base class, when its repository is on the path
    from leaderboard.autoagents.autonomous_agent import AutonomousAgent, Track
except ImportError:  # a stand-in with the surface the leaderboard calls (said in the docstring)
    from enum import Enum

    class Track(Enum):  # type: ignore[no-redef]
        SENSORS = "SENSORS"
        MAP = "MAP"

    class AutonomousAgent:  # type: ignore[no-redef]
        def __init__(self, carla_host: str = "localhost", carla_port: int = 2000, debug: bool = False) -> None:
            self.track = Track.SENSORS
            self._global_plan = None
            self._global_plan_world_coord = None

        def set_global_plan(self, global_plan_gps: list, global_plan_world_coord: list) -> None:
            self._global_plan = global_plan_gps
            self._global_plan_world_coord = global_plan_world_coord


def get_entry_point() -> str:
    return "DeepSightLeaderboardAgent"


EARTH_RADIUS = 6378137.0  # CARLA's EARTH_RADIUS_EQUA (metres)
HZ_LEADERBOARD, HZ_MODEL = 20.0, 10.0
NEAR_M, FAR_M = 4.0, 50.0  # target point and far command point ahead of the ego (as the embedded world)
# Bench2Drive's camera rig (x forward, y right, z up, metres; yaw degrees; fov degrees), 1600 x 900
RIG = {
    "CAM_FRONT": (0.80, 0.00, 1.60, 0.0, 70.0), "CAM_FRONT_LEFT": (0.27, -0.55, 1.60, -55.0, 70.0),
    "CAM_FRONT_RIGHT": (0.27, 0.55, 1.60, 55.0, 70.0), "CAM_BACK": (-2.00, 0.00, 1.60, 180.0, 110.0),
    "CAM_BACK_LEFT": (-0.32, -0.55, 1.60, -110.0, 70.0), "CAM_BACK_RIGHT": (-0.32, 0.55, 1.60, 110.0, 70.0),
}
WIDTH, HEIGHT = 1600, 900


def gps_to_world(lat: float, lon: float, lat_ref: float = 0.0, lon_ref: float = 0.0) -> tuple[float, float]:
    """CARLA world (x, y) metres of a GNSS fix: the inverse of the simulator's Mercator
    location-to-GNSS around the map's geo-reference."""
    scale = math.cos(math.radians(lat_ref))
    mx0 = scale * math.radians(lon_ref) * EARTH_RADIUS
    my0 = scale * EARTH_RADIUS * math.log(math.tan(math.radians(90.0 + lat_ref) / 2))
    mx = scale * math.radians(lon) * EARTH_RADIUS
    my = scale * EARTH_RADIUS * math.log(math.tan(math.radians(90.0 + lat) / 2))
    return mx - mx0, -(my - my0)


# carla::rpc::WheelPhysicsControl's max_steer_angle default in CARLA 0.9.15 (degrees); the
# hero's own value, when the server can be asked, wins (`hero_max_steer_deg`)
CARLA_MAX_STEER_DEG = 70.0


def hero_max_steer_deg() -> float | None:
    """The hero vehicle's largest front-wheel max_steer_angle (degrees) from the server,
    through the leaderboard's CarlaDataProvider; None where there is no leaderboard, no
    hero or no physics control to read (the caller falls back to CARLA's default)."""
    try:
        from srunner.scenariomanager.carla_data_provider import CarlaDataProvider
    except ImportError:
        return None
    hero = CarlaDataProvider.get_hero_actor()
    if hero is None:
        return None
    wheels = list(hero.get_physics_control().wheels)
    angles = [float(w.max_steer_angle) for w in wheels[:2]]  # CARLA lists the front wheels first
    return max(angles) if angles and max(angles) > 0 else None


@dataclass
class AgentConf:
    """`setup(path)`: a run folder or .ckpt, or a YAML file with these keys."""

    run: str = ""
    checkpoint: str = "last"
    replan_hz: float = 2.0
    threads: int | None = None
    lat_ref: float = 0.0
    lon_ref: float = 0.0
    save_path: str | None = None  # metric_info.json goes here ($SAVE_PATH wins)
    # The follower's keys (deepsight.sim.controller.FollowerConfig). Without max_steer_deg
    # (the wheel angle at steer = 1) it is read from the hero's physics control at the first
    # tick (the front wheels' max_steer_angle), else CARLA's default (`CARLA_MAX_STEER_DEG`).
    follower: dict = field(default_factory=dict)

    @classmethod
    def load(cls, path: str | Path) -> AgentConf:
        p = Path(path)
        if p.is_dir() or p.suffix == ".ckpt":
            return cls(run=str(p))
        if p.suffix not in (".yaml", ".yml") or not p.is_file():
            raise ValueError(f"agent config {p}: give a run folder, a .ckpt or a .yaml with keys "
                             f"{sorted(cls.__dataclass_fields__)}")
        d = yaml.safe_load(p.read_text()) or {}
        if not isinstance(d, dict):
            raise ValueError(f"{p}: an agent config must be a mapping of keys {sorted(cls.__dataclass_fields__)}")
        unknown = sorted(set(d) - set(cls.__dataclass_fields__))
        if unknown:
            raise ValueError(f"{p}: unknown key(s) {unknown}; known: {sorted(cls.__dataclass_fields__)}")
        return cls(**d)


class DeepSightLeaderboardAgent(AutonomousAgent):
    """See the module docstring."""

    def setup(self, path_to_conf_file: str) -> None:
        self.track = Track.SENSORS
        self.conf = AgentConf.load(path_to_conf_file)
        self.agent = DeepSightAgent(self.conf.run, self.conf.checkpoint, replan_hz=self.conf.replan_hz,
                                    hz=HZ_MODEL, threads=self.conf.threads)
        self.follower: TrajectoryFollower | None = None  # at the first tick: the hero exists by then
        self.max_steer_from = ""
        self.ticks = 0
        self.frame = 0
        self.control = carla.VehicleControl(throttle=0.0, steer=0.0, brake=1.0)
        self.yaw = 0.0
        self.nan_compass = 0
        self.route: RouteFrame | None = None
        self.metric_log: dict[str, dict[str, Any]] = {}

    def sensors(self) -> list[dict[str, Any]]:
        cams = [{"type": "sensor.camera.rgb", "id": name, "x": x, "y": y, "z": z, "roll": 0.0, "pitch": 0.0,
                 "yaw": yaw, "width": WIDTH, "height": HEIGHT, "fov": fov} for name, (x, y, z, yaw, fov) in RIG.items()]
        return [*cams,
                {"type": "sensor.other.gnss", "id": "GPS", "x": 0.0, "y": 0.0, "z": 0.0},
                {"type": "sensor.other.imu", "id": "IMU", "x": 0.0, "y": 0.0, "z": 0.0, "roll": 0.0, "pitch": 0.0,
                 "yaw": 0.0, "sensor_tick": 1.0 / HZ_LEADERBOARD},
                {"type": "sensor.speedometer", "id": "SPEED", "reading_frequency": HZ_LEADERBOARD}]

    # ------------------------------------------------------------------ route
    def _route(self) -> tuple[RouteFrame, np.ndarray]:
        if self.route is None:
            plan = self._global_plan_world_coord
            if not plan:
                raise RuntimeError("the leaderboard gave no global plan (set_global_plan) before run_step")
            pts = np.array([[tr.location.x, tr.location.y] for tr, _ in plan], float)
            cmds = np.array([int(getattr(opt, "value", opt)) for _, opt in plan], int)
            keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-3])  # no zero segments
            self.route, self.commands = RouteFrame(pts[keep]), cmds[keep]
            self.progress = 0.0
        return self.route, self.commands

    def route_points(self, x: float, y: float) -> RoutePoints:
        """The near target and far command point ahead of the ego's (monotone) progress."""
        fr, cmds = self._route()
        s = float(fr.project(np.array([[x, y]]), self.progress - 5.0, self.progress + 30.0)[0][0])
        self.progress = max(self.progress, min(s, fr.length))
        last = len(fr.s) - 1
        near = min(int(np.searchsorted(fr.s, self.progress + NEAR_M)), last)
        far = min(int(np.searchsorted(fr.s, self.progress + FAR_M)), last)
        nxt = min(near + 1, last)
        return RoutePoints(target=tuple(map(float, fr.points[near])), near=tuple(map(float, fr.points[near])),
                           command_near=int(cmds[near]), far=tuple(map(float, fr.points[far])),
                           command_far=int(cmds[far]), next_command=int(cmds[nxt]),
                           completion=float(min(1.0, self.progress / max(fr.length, 1e-6))))

    # ------------------------------------------------------------------ one tick
    def ego_state(self, input_data: dict[str, tuple[int, Any]]) -> tuple[Actor, EgoDynamics]:
        """The ego's pose, speed and motion from GNSS, IMU and speedometer (module docstring)."""
        lat, lon = float(input_data["GPS"][1][0]), float(input_data["GPS"][1][1])
        imu = np.asarray(input_data["IMU"][1], float)  # accel xyz, gyro xyz, compass
        speed = float(input_data["SPEED"][1]["speed"])
        if math.isnan(imu[6]):
            self.nan_compass += 1  # keep the last yaw
        else:
            self.yaw = compass_to_yaw(float(imu[6]))
        x, y = gps_to_world(lat, lon, self.conf.lat_ref, self.conf.lon_ref)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        acc = (c * imu[0] - s * imu[1], s * imu[0] + c * imu[1], float(imu[2]))
        ego = Actor(id=1, kind=EGO, x=x, y=y, yaw=self.yaw, length=4.89, width=2.16, height=1.49, speed=speed)
        dynamics = EgoDynamics(acceleration=tuple(map(float, acc)),
                               angular_velocity=tuple(float(math.degrees(w)) for w in imu[3:6]),  # deg/s, as CARLA
                               throttle=self.control.throttle, steer=self.control.steer, brake=self.control.brake)
        return ego, dynamics

    def observation(self, input_data: dict[str, tuple[int, Any]], ego: Actor, dynamics: EgoDynamics) -> Observation:
        """The leaderboard's sensor data as the embedded world's Observation (module docstring)."""
        images = {}
        for name in self.agent.frames.sensors:  # only the cameras the run reads (1600 x 900 each)
            if name in input_data:
                bgra = np.asarray(input_data[name][1])
                images[name] = np.ascontiguousarray(bgra[:, :, 2::-1])  # BGRA -> RGB
        t = self.frame / HZ_MODEL
        return Observation(frame=self.frame, t=t, ego=ego, dynamics=dynamics, route=self.route_points(ego.x, ego.y),
                           snapshot=Snapshot(self.frame, t, ego, []), images=images)

    def run_step(self, input_data: dict[str, tuple[int, Any]], timestamp: float) -> carla.VehicleControl:
        tick = self.ticks
        self.ticks += 1
        ego, dynamics = self.ego_state(input_data)
        if tick % round(HZ_LEADERBOARD / HZ_MODEL) == 0:  # a model frame; the tick between repeats it
            obs = self.observation(input_data, ego, dynamics)
            traj = self.agent.act(obs)
            ctl = self._follower().control(traj, ego.speed)
            self.control = carla.VehicleControl(throttle=float(ctl.throttle), steer=float(ctl.steer),
                                                brake=float(ctl.brake))
            self.frame += 1
        self._log(ego, dynamics)  # every tick, as Bench2Drive's agents log it
        return self.control

    def _follower(self) -> TrajectoryFollower:
        """The follower, built at the first tick with the hero's wheel angle (see AgentConf)."""
        if self.follower is None:
            keys = dict(self.conf.follower)
            self.max_steer_from = "agent config"
            if "max_steer_deg" not in keys:
                angle = hero_max_steer_deg()
                keys["max_steer_deg"] = CARLA_MAX_STEER_DEG if angle is None else angle
                self.max_steer_from = "CARLA default" if angle is None else "hero physics control"
            self.follower = TrajectoryFollower(from_dict(FollowerConfig, keys, "follower config"))
        return self.follower

    def _log(self, e: Actor, d: EgoDynamics) -> None:
        c, s = math.cos(e.yaw), math.sin(e.yaw)
        self.metric_log[str(len(self.metric_log))] = {
            "acceleration": list(d.acceleration), "angular_velocity": list(d.angular_velocity),
            "forward_vector": [c, s, 0.0], "right_vector": [-s, c, 0.0],
            "location": [e.x, e.y, 0.0], "rotation": [0.0, 0.0, math.degrees(e.yaw)],
        }

    def destroy(self) -> None:
        """Write metric_info.json (and the run's per-replan log) where the leaderboard saves."""
        out = os.environ.get("SAVE_PATH") or self.conf.save_path
        if out and self.metric_log:
            write_json_atomic(Path(out) / "metric_info.json", self.metric_log)
            summary = self.agent.finish()
            summary["nan_compass"] = self.nan_compass
            if self.follower is not None:
                summary["max_steer_deg"] = {"value": self.follower.cfg.max_steer_deg, "from": self.max_steer_from}
            (Path(out) / "predictions.jsonl").write_text(
                "".join(json.dumps(r) + "\n" for r in summary.pop("predictions")))
            write_json_atomic(Path(out) / "agent.json", summary)
