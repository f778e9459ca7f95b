"""A tiny nuScenes sample in the devkit's own layout, for data tests: `<root>/v1.0-mini/`
with the ten JSON tables the reader needs (scene, sample, sample_data, ego_pose,
calibrated_sensor, sensor, sample_annotation, instance, category, log) and small keyframe
JPEGs of the six cameras under `<root>/samples/CAM_*/`.

Three scenes of 12 keyframes (2 Hz) in nuScenes' right-handed global frame (x east, y
north, yaw counter-clockwise), with known ego motion (`ego_pose`):
- scene-0061: north at 5 m/s, turning left (counter-clockwise) from keyframe 2;
- scene-0103: east at 4 m/s, straight, with a parked car 12 m ahead and 4 m to its right
  (clear of the recorded path) and a pedestrian standing on the path 13.5 m ahead;
- scene-0553: east at 5 m/s, turning right from keyframe 2.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

CHANNELS = ("CAM_FRONT", "CAM_FRONT_LEFT", "CAM_FRONT_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT")
FRAMES = 12
T0 = 1_533_151_603_000_000  # us
# name: (location, start x, y, yaw, speed, turn from keyframe, yaw rate rad/s)
SCENES = {
    "scene-0061": ("singapore-onenorth", 400.0, 1100.0, math.pi / 2, 5.0, 2, 0.3),
    "scene-0103": ("boston-seaport", 600.0, 1600.0, 0.0, 4.0, None, 0.0),
    "scene-0553": ("singapore-onenorth", 800.0, 1200.0, 0.0, 5.0, 2, -0.3),
}
CAR_AHEAD, CAR_RIGHT = 12.0, 4.0  # scene-0103's parked car, m from the start
WALKER_AHEAD = 13.5  # scene-0103's pedestrian, on the path


def ego_pose(name: str, i: int) -> tuple[float, float, float]:
    """(x, y, yaw) in nuScenes' frame at keyframe i of a scene."""
    _, x0, y0, yaw0, v, turn, rate = SCENES[name]
    dt = 0.5
    if turn is None or i <= turn:
        return x0 + v * i * dt * math.cos(yaw0), y0 + v * i * dt * math.sin(yaw0), yaw0
    xs, ys, _ = ego_pose(name, turn)
    tau = (i - turn) * dt
    r, yaw = v / rate, yaw0 + rate * tau
    return xs + r * (math.sin(yaw) - math.sin(yaw0)), ys - r * (math.cos(yaw) - math.cos(yaw0)), yaw


def quat(yaw: float) -> list[float]:
    """nuScenes' (w, x, y, z) quaternion of a yaw about z."""
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def write_nuscenes(root: Path, version: str = "v1.0-mini", size: tuple[int, int] = (64, 36)) -> Path:
    """Write the sample under `root`; returns the version's tables folder."""
    root = Path(root)
    t: dict[str, list] = {k: [] for k in ("scene", "sample", "sample_data", "ego_pose", "calibrated_sensor", "sensor",
                                          "sample_annotation", "instance", "category", "log")}
    for ch in (*CHANNELS, "LIDAR_TOP"):
        t["sensor"].append({"token": f"sensor-{ch}", "channel": ch,
                            "modality": "lidar" if ch == "LIDAR_TOP" else "camera"})
        t["calibrated_sensor"].append({"token": f"cs-{ch}", "sensor_token": f"sensor-{ch}", "translation": [0, 0, 1.5],
                                       "rotation": [1, 0, 0, 0], "camera_intrinsic": []})
    for cat in ("vehicle.car", "human.pedestrian.adult", "movable_object.barrier"):
        t["category"].append({"token": f"cat-{cat}", "name": cat, "description": ""})
    for s, (name, (location, *_)) in enumerate(SCENES.items()):
        t["log"].append({"token": f"log-{name}", "logfile": name, "vehicle": "n015", "date_captured": "2018-08-01",
                         "location": location})
        tokens = [f"{name}-s{i:02d}" for i in range(FRAMES)]
        t["scene"].append({"token": f"scene-token-{name}", "log_token": f"log-{name}", "nbr_samples": FRAMES,
                           "first_sample_token": tokens[0], "last_sample_token": tokens[-1], "name": name,
                           "description": location})
        for i, tok in enumerate(tokens):
            ts = T0 + s * 10**8 + i * 500_000
            t["sample"].append({"token": tok, "timestamp": ts, "scene_token": f"scene-token-{name}",
                                "prev": tokens[i - 1] if i else "", "next": tokens[i + 1] if i + 1 < FRAMES else ""})
            x, y, yaw = ego_pose(name, i)
            for c, ch in enumerate((*CHANNELS, "LIDAR_TOP")):
                sd = f"{tok}-{ch}"
                t["ego_pose"].append({"token": f"ep-{sd}", "timestamp": ts, "translation": [x, y, 0.0],
                                      "rotation": quat(yaw)})
                filename = (f"samples/{ch}/{name}__{ch}__{ts}.jpg" if ch != "LIDAR_TOP"
                            else f"samples/LIDAR_TOP/{name}__{ts}.pcd.bin")
                t["sample_data"].append({"token": sd, "sample_token": tok, "ego_pose_token": f"ep-{sd}",
                                         "calibrated_sensor_token": f"cs-{ch}", "timestamp": ts,
                                         "fileformat": "jpg" if ch != "LIDAR_TOP" else "pcd", "is_key_frame": True,
                                         "height": size[1], "width": size[0], "filename": filename,
                                         "prev": "", "next": ""})
                if ch != "LIDAR_TOP":
                    img = np.full((size[1], size[0], 3), (40 * c, 255 - 20 * i, 80 + 50 * s), np.uint8)
                    path = root / filename
                    path.parent.mkdir(parents=True, exist_ok=True)
                    cv2.imwrite(str(path), img)
    x0, y0 = SCENES["scene-0103"][1:3]
    objects = [("car-0103", "vehicle.car", (x0 + CAR_AHEAD, y0 - CAR_RIGHT), [2.0, 4.0, 1.6]),  # (w, l, h)
               ("walker-0103", "human.pedestrian.adult", (x0 + WALKER_AHEAD, y0), [0.6, 0.6, 1.7]),
               ("barrier-0061", "movable_object.barrier", (400.0 + 5.0, 1100.0 + 3.0), [2.0, 0.5, 1.0])]
    for inst, cat, (bx, by), size_wlh in objects:
        scene = "scene-" + inst.split("-")[1]
        anns = [f"ann-{inst}-{i:02d}" for i in range(FRAMES)]
        t["instance"].append({"token": inst, "category_token": f"cat-{cat}", "nbr_annotations": FRAMES,
                              "first_annotation_token": anns[0], "last_annotation_token": anns[-1]})
        for i, ann in enumerate(anns):
            t["sample_annotation"].append({
                "token": ann, "sample_token": f"{scene}-s{i:02d}", "instance_token": inst, "visibility_token": "4",
                "attribute_tokens": [], "translation": [bx, by, 0.8], "size": size_wlh, "rotation": quat(0.0),
                "prev": anns[i - 1] if i else "", "next": anns[i + 1] if i + 1 < FRAMES else "",
                "num_lidar_pts": 10, "num_radar_pts": 0})
    tables = root / version
    tables.mkdir(parents=True, exist_ok=True)
    for name, rows in t.items():
        (tables / f"{name}.json").write_text(json.dumps(rows))
    return tables
