"""Write embedded-world clips in Bench2Drive's layout (docs/data_format.md).

    <Scenario>_<Town>_Route<id>_Weather<w>/
      anno/00000.json.gz ...              Bench2Drive's keys + extras (static_props, scene_labels)
      camera/rgb_front/00000.jpg ...      six cameras (JPEG), camera/rgb_top_down/ (JPEG)
      camera/bev_semantic/00000.png ...   class ids (lossless PNG)
      meta.json                           clip-level facts (written last)

A clip is written into a hidden temporary folder (`.<name>.tmp`) and renamed to its
final name only when complete, so an interrupted clip is never taken for a finished one
(readers skip folders starting with '.'; a later run replaces the leftover).

Annotation values that Bench2Drive's Think2Drive expert defines and ours derives:
- `throttle, steer, brake` are the control the world applied at this frame;
- `should_brake` is 1 when the expert's decision at this frame is to slow or stop
  (`stop`, `decelerate`, `wait_gap`);
- `only_ap_brake` is 1 when the applied control brakes although the expert's decision
  is not a braking one (the low-level follower braked, e.g. to hold its speed);
- `weather` holds our visual weather (colours are BGR), not CARLA's weather parameters.
Boxes carry each actor's world -> local matrix under Bench2Drive's key for its class:
`world2ego` (ego), `world2vehicle`, `world2ped` (walkers), `world2sign` (lights, signs,
static props).
"""

from __future__ import annotations

import gzip
import json
import math
import os
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

import deepsight
from deepsight.conventions import BEV_CLASSES, CUES, EXPERT_ACTIONS
from deepsight.sim.bev import light_state
from deepsight.sim.sensors import (
    BEV_SENSORS,
    SensorConfig,
    invert_rigid,
    pose_matrix,
    world2cam,
)
from deepsight.sim.state import (
    B2D_CLASS,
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
    Observation,
    Weather,
)

# Clip folder of each sensor (Bench2Drive's names).
FOLDERS: dict[str, str] = {
    "CAM_FRONT": "rgb_front", "CAM_FRONT_LEFT": "rgb_front_left", "CAM_FRONT_RIGHT": "rgb_front_right",
    "CAM_BACK": "rgb_back", "CAM_BACK_LEFT": "rgb_back_left", "CAM_BACK_RIGHT": "rgb_back_right",
    "rgb_top_down": "rgb_top_down", "bev_semantic": "bev_semantic",
}
HZ = 10
BOX_RANGE_M = 100.0  # Bench2Drive annotates objects within 100 m
BRAKE_ACTIONS = ("stop", "decelerate", "wait_gap")
EXPERT_NAME = "think2drive-embedded"
STATIC_PROP = "static_prop"  # the class of cones and barriers under `static_props`
# Blueprint-like type ids for actors the world gives none.
DEFAULT_TYPE_ID = {
    EGO: "vehicle.lincoln.mkz_2020", CAR: "vehicle.embedded.car", TRUCK: "vehicle.embedded.truck",
    EMERGENCY: "vehicle.embedded.ambulance", WALKER: "walker.pedestrian.embedded",
    CONE: "static.prop.constructioncone", BARRIER: "static.prop.streetbarrier",
    TRAFFIC_LIGHT: "traffic.traffic_light", STOP_SIGN: "traffic.stop",
}
_MATRIX_KEY = {"ego_vehicle": "world2ego", "vehicle": "world2vehicle", "walker": "world2ped",
               "traffic_light": "world2sign", "traffic_sign": "world2sign", STATIC_PROP: "world2sign"}


class ClipWriteError(ValueError):
    """Input that cannot go into a clip; the message names the clip, frame and key."""


def clip_name(scenario: str, route_id: int | str, weather_id: int, town: str = "Embedded") -> str:
    """Bench2Drive's clip folder name, e.g. HardBreakRoute_Embedded_Route2100_Weather3."""
    return f"{scenario}_{town}_Route{route_id}_Weather{weather_id}"


def is_complete(clip_dir: str | Path) -> bool:
    """A finished clip: its final folder exists with `meta.json` (written just before the
    rename) and one annotation per frame."""
    d = Path(clip_dir)
    meta = d / "meta.json"
    if d.name.startswith(".") or not meta.is_file():
        return False
    try:
        frames = int(json.loads(meta.read_text())["frames"])
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return len(list((d / "anno").glob("*.json.gz"))) == frames


# ---------------------------------------------------------------- annotation records


def _r(x: float, nd: int = 6) -> float:
    return round(float(x), nd)


def _mat(m: np.ndarray) -> list[list[float]]:
    return np.round(np.asarray(m, dtype=np.float64), 6).tolist()


def _state_of(a: Actor, obs: Observation) -> str:
    if a.kind == TRAFFIC_LIGHT:
        return light_state(obs.snapshot, a.id) or "unknown"
    return a.state if a.state in ("dynamic", "static") else "dynamic"


def box_record(a: Actor, ego: Actor, obs: Observation) -> dict[str, Any]:
    """A Bench2Drive bounding-box entry for one actor (world frame, degrees, half sizes)."""
    cls = STATIC_PROP if a.kind in (CONE, BARRIER) else B2D_CLASS.get(a.kind)
    if cls is None:
        raise ClipWriteError(f"actor {a.id}: kind {a.kind!r} has no Bench2Drive class")
    box: dict[str, Any] = {
        "class": cls,
        "id": str(a.id),
        "type_id": a.type_id or DEFAULT_TYPE_ID[a.kind],
        "location": [_r(a.x), _r(a.y), _r(a.z)],
        "rotation": [0.0, 0.0, _r(math.degrees(a.yaw))],  # pitch, roll, yaw
        "center": [_r(a.x), _r(a.y), _r(a.z + a.height / 2)],
        "extent": [_r(a.length / 2), _r(a.width / 2), _r(a.height / 2)],
        "speed": _r(a.speed),
        "distance": _r(math.hypot(a.x - ego.x, a.y - ego.y)),
        _MATRIX_KEY[cls]: _mat(invert_rigid(pose_matrix(a.x, a.y, a.z, a.yaw))),
    }
    if cls in ("vehicle", "ego_vehicle"):
        box["state"] = "dynamic" if cls == "ego_vehicle" else _state_of(a, obs)
    if a.kind == EMERGENCY:
        box["siren"] = bool(a.siren)
    if cls == "traffic_light":
        box["state"] = _state_of(a, obs)
    if cls in ("traffic_light", "traffic_sign"):
        box["affects_ego"] = bool(a.affects_ego)
    return box


def camera_record(calibration: dict[str, dict], ego: Actor) -> dict[str, dict]:
    """Bench2Drive's `sensors` entry: per camera intrinsic, world2cam (this frame), cam2ego,
    plus the camera's world location/rotation, image size and fov as Bench2Drive has them."""
    out = {}
    for name, cal in calibration.items():
        w2c = world2cam(ego, cal["cam2ego"])
        c2w = invert_rigid(w2c)
        yaw = math.degrees(ego.yaw) + cal["mount"].yaw
        out[name] = {
            "intrinsic": _mat(cal["intrinsic"]),
            "world2cam": _mat(w2c),
            "cam2ego": _mat(cal["cam2ego"]),
            "location": [_r(v) for v in c2w[:3, 3]],
            "rotation": [0.0, 0.0, _r((yaw + 180.0) % 360.0 - 180.0)],
            "image_size_x": int(cal["width"]),
            "image_size_y": int(cal["height"]),
            "fov": float(cal["fov"]),
        }
    return out


def _check_labels(labels: dict, expert_action: str, where: str) -> dict:
    if expert_action not in EXPERT_ACTIONS:
        raise ClipWriteError(f"{where}: expert action {expert_action!r} is not one of {EXPERT_ACTIONS}")
    out = dict(labels)
    bad = [c for c in out.get("cues", []) if c not in CUES]
    if bad:
        raise ClipWriteError(f"{where}: unknown scene_labels cues {bad} (known: {CUES})")
    out.setdefault("scenario", "")
    out.setdefault("cues", [])
    out.setdefault("details", {})
    out["expert_action"] = expert_action
    return out


def anno_record(obs: Observation, control: Control, expert_action: str, calibration: dict[str, dict],
                weather: Weather, where: str = "", plan: np.ndarray | None = None) -> dict[str, Any]:
    """The annotation of one frame, Bench2Drive's keys first, then our extras (`plan`: the
    expert's planned ego positions at 0.5 .. 2.0 s, ego frame, as `expert_plan`)."""
    ego, route, dyn = obs.ego, obs.route, obs.dynamics
    where = where or f"frame {obs.frame}"
    if ego.kind != EGO:
        raise ClipWriteError(f"{where}: obs.ego has kind {ego.kind!r}, expected {EGO!r}")
    boxes = [box_record(ego, ego, obs)]  # element 0: the ego_vehicle
    props = []
    for a in obs.snapshot.actors:
        if a.kind == EGO:
            raise ClipWriteError(f"{where}: snapshot.actors holds an ego (id {a.id}); the ego is separate")
        if math.hypot(a.x - ego.x, a.y - ego.y) > BOX_RANGE_M:
            continue
        b = box_record(a, ego, obs)
        (props if b["class"] == STATIC_PROP else boxes).append(b)
    for key, v in (("throttle", control.throttle), ("brake", control.brake)):
        if not 0.0 <= v <= 1.0:
            raise ClipWriteError(f"{where}: control.{key} = {v} is outside [0, 1]")
    if not -1.0 <= control.steer <= 1.0:
        raise ClipWriteError(f"{where}: control.steer = {control.steer} is outside [-1, 1]")
    braking_decision = expert_action in BRAKE_ACTIONS
    ego_keys = ego_fields(obs)  # the keys a sample reads, as the live agent computes them
    rec = {
        **{k: ego_keys[k] for k in ("x", "y", "theta", "speed", "acceleration")},
        "angular_velocity": [_r(v) for v in dyn.angular_velocity],
        "throttle": _r(control.throttle), "steer": _r(control.steer), "brake": _r(control.brake),
        "reverse": False,
        **{k: ego_keys[k] for k in ("x_command_far", "y_command_far", "command_far")},
        "x_command_near": _r(route.near[0]), "y_command_near": _r(route.near[1]),
        "command_near": ego_keys["command_near"],
        "x_target": ego_keys["x_target"], "y_target": ego_keys["y_target"],
        "next_command": int(route.next_command),
        "should_brake": int(braking_decision),
        "only_ap_brake": int(control.brake > 0.0 and not braking_decision),
        "weather": asdict(weather),
        "sensors": camera_record(calibration, ego),
        "bounding_boxes": boxes,
        "static_props": props,
        "scene_labels": _check_labels(obs.scene_labels, expert_action, where),
    }
    if plan is not None:
        wp = np.asarray(plan, dtype=np.float64)
        if wp.ndim != 2 or wp.shape[1] != 2 or not np.isfinite(wp).all():
            raise ClipWriteError(f"{where}: expert plan must be finite [N, 2], got shape {wp.shape}")
        rec["expert_plan"] = [[_r(x), _r(y)] for x, y in wp]
    return rec


def ego_fields(obs: Observation) -> dict[str, Any]:
    """The annotation keys a training sample reads (pose, speed, acceleration, target point,
    command, the far command point), rounded as clips store them. The closed-loop agent builds its live frames with
    this same function, so a live sample equals the recorded one (deepsight.data.live)."""
    ego, route = obs.ego, obs.route
    return {
        "x": _r(ego.x), "y": _r(ego.y), "theta": _r(ego.yaw), "speed": _r(ego.speed),
        "acceleration": [_r(v) for v in obs.dynamics.acceleration],
        "x_target": _r(route.target[0]), "y_target": _r(route.target[1]),
        "command_near": int(route.command_near),
        "x_command_far": _r(route.far[0]), "y_command_far": _r(route.far[1]), "command_far": int(route.command_far),
    }


# ---------------------------------------------------------------- the writer


@dataclass
class ClipInfo:
    """What names and describes one clip."""

    scenario: str
    route_id: int | str
    seed: int
    weather_id: int
    town: str = "Embedded"

    @property
    def name(self) -> str:
        return clip_name(self.scenario, self.route_id, self.weather_id, self.town)


class ClipWriter:
    """Writes one clip frame by frame into a temporary folder, renamed when finished.

        with ClipWriter(root, info, suite.calibration(), sensor_cfg, weather) as w:
            for each step: w.add(obs, images, control, expert_action)
            w.finish()
    Leaving the block by an exception (or without `finish`) removes the temporary folder.
    """

    def __init__(self, root: str | Path, info: ClipInfo, calibration: dict[str, dict], sensor_cfg: SensorConfig,
                 weather: Weather, jpeg_quality: int = 85, png_compression: int = 1):
        if not 1 <= jpeg_quality <= 100:
            raise ClipWriteError(f"jpeg_quality must be in 1..100, got {jpeg_quality}")
        self.root, self.info = Path(root), info
        self.final = self.root / info.name
        if self.final.exists():
            raise FileExistsError(f"{self.final}: clip already exists (finished clips are skipped, not rewritten)")
        self.tmp = self.root / f".{info.name}.tmp"
        if self.tmp.exists():
            shutil.rmtree(self.tmp)  # left over by an interrupted run
        self.calibration, self.sensor_cfg, self.weather = calibration, sensor_cfg, weather
        self.jpeg = [int(cv2.IMWRITE_JPEG_QUALITY), int(jpeg_quality)]
        self.png = [int(cv2.IMWRITE_PNG_COMPRESSION), int(png_compression)]
        self.names = tuple(calibration) + BEV_SENSORS
        for d in ["anno"] + [f"camera/{FOLDERS[n]}" for n in self.names]:
            (self.tmp / d).mkdir(parents=True)
        self.frames = 0
        self._done = False

    def __enter__(self) -> ClipWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self._done:
            self.abort()

    def add(self, obs: Observation, images: dict[str, np.ndarray], control: Control, expert_action: str,
            plan: np.ndarray | None = None) -> None:
        """Write frame `self.frames`: every sensor image and the annotation (`plan`: the
        expert's trajectory waypoints, stored as `expert_plan`)."""
        i = self.frames
        where = f"{self.info.name} frame {i}"
        missing = [n for n in self.names if n not in images]
        if missing:
            raise ClipWriteError(f"{where}: images lack {missing}")
        rec = anno_record(obs, control, expert_action, self.calibration, self.weather, where, plan)
        for n in self.names:
            img = images[n]
            want = (self._shape(n), np.uint8)
            if (img.shape, img.dtype) != want:
                raise ClipWriteError(f"{where}: {n} is {img.shape} {img.dtype}, expected {want[0]} uint8")
            folder = self.tmp / "camera" / FOLDERS[n]
            if n == "bev_semantic":
                ok = cv2.imwrite(str(folder / f"{i:05d}.png"), img, self.png)
            else:
                ok = cv2.imwrite(str(folder / f"{i:05d}.jpg"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR), self.jpeg)
            if not ok:
                raise OSError(f"{where}: could not write {n} image under {folder}")
        data = json.dumps(rec, separators=(",", ":")).encode()  # the C encoder: json.dump streams in Python
        with gzip.open(self.tmp / "anno" / f"{i:05d}.json.gz", "wb", compresslevel=6) as f:
            f.write(data)
        self.frames += 1

    def _shape(self, name: str) -> tuple[int, ...]:
        s = self.sensor_cfg.bev.size
        if name == "bev_semantic":
            return (s, s)
        if name == "rgb_top_down":
            return (s, s, 3)
        return (self.sensor_cfg.height, self.sensor_cfg.width, 3)

    def meta(self, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        bev = self.sensor_cfg.bev
        meta = {
            "scenario": self.info.scenario, "route_id": self.info.route_id, "seed": self.info.seed,
            "weather_id": self.info.weather_id, "town": self.info.town, "hz": HZ, "frames": self.frames,
            "cameras": {n: {"width": int(c["width"]), "height": int(c["height"]), "fov": float(c["fov"]),
                            "folder": FOLDERS[n]} for n, c in self.calibration.items()},
            "bev": {"size": bev.size, "meters_per_pixel": bev.meters_per_pixel, "ego_pixel": list(bev.ego_pixel)},
            "bev_classes": {str(k): v for k, v in BEV_CLASSES.items()},
            "expert": EXPERT_NAME,
            "deepsight_version": deepsight.__version__,
            "jpeg_quality": self.jpeg[1],
        }
        meta.update(extra or {})
        return meta

    def finish(self, extra_meta: dict[str, Any] | None = None) -> Path:
        """Write meta.json and move the clip to its final name; returns the final path."""
        if self.frames == 0:
            raise ClipWriteError(f"{self.info.name}: no frames to write")
        (self.tmp / "meta.json").write_text(json.dumps(self.meta(extra_meta), indent=1))
        if self.final.exists():
            raise FileExistsError(f"{self.final}: appeared while this clip was being written")
        os.replace(self.tmp, self.final)  # atomic on one filesystem
        self._done = True
        return self.final

    def abort(self) -> None:
        """Remove the temporary folder (an unfinished clip leaves nothing behind)."""
        shutil.rmtree(self.tmp, ignore_errors=True)
        self._done = True

