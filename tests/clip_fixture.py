"""A small clip in the Bench2Drive layout for data tests: the ego drives an arc at a known
speed, so poses, waypoints and images are predictable."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import cv2
import numpy as np

CAMS = ("rgb_front", "rgb_front_left", "rgb_front_right", "rgb_back", "rgb_back_left", "rgb_back_right")


def arc_pose(i: int, speed: float = 5.0, yaw_rate: float = 0.1, hz: float = 10.0) -> tuple[float, float, float]:
    t = i / hz
    if abs(yaw_rate) < 1e-9:
        return speed * t, 0.0, 0.0
    r = speed / yaw_rate
    yaw = yaw_rate * t
    return r * np.sin(yaw), r * (1 - np.cos(yaw)), yaw


def write_clip(root: Path, name: str = "ParkedObstacle_Embedded_Route1_Weather0", frames: int = 60,
               speed: float = 5.0, yaw_rate: float = 0.1, size: tuple[int, int] = (84, 140)) -> Path:
    clip = Path(root) / name
    (clip / "anno").mkdir(parents=True)
    h, w = size
    for i in range(frames):
        x, y, yaw = arc_pose(i, speed, yaw_rate)
        tx, ty, _ = arc_pose(i + 30, speed, yaw_rate)
        anno = {
            "x": x, "y": y, "theta": yaw, "speed": speed,
            "acceleration": [-speed * yaw_rate * np.sin(yaw), speed * yaw_rate * np.cos(yaw), 0.0],
            "angular_velocity": [0.0, 0.0, yaw_rate],
            "x_target": tx, "y_target": ty, "command_near": 4, "command_far": 4,
            "x_command_near": tx, "y_command_near": ty, "x_command_far": tx, "y_command_far": ty,
            "bounding_boxes": [{"class": "ego_vehicle", "id": 0, "location": [x, y, 0], "rotation": [0, 0, np.degrees(yaw)],
                                "extent": [2.4, 1.0, 0.8]}],
            "scene_labels": {"scenario": "ParkedObstacle", "cues": ["parked_obstacle"] if i > 30 else [],
                             "expert_action": "follow_lane", "details": {}},
        }
        with gzip.open(clip / "anno" / f"{i:05d}.json.gz", "wt") as f:
            json.dump(anno, f)
        for k, cam in enumerate(CAMS):
            (clip / "camera" / cam).mkdir(parents=True, exist_ok=True)
            img = np.full((h, w, 3), (i * 3) % 256, np.uint8)
            img[:, :, 2] = k * 40  # the camera index is readable from the image
            cv2.imwrite(str(clip / "camera" / cam / f"{i:05d}.jpg"), img)
    (clip / "meta.json").write_text(json.dumps({"scenario": "ParkedObstacle", "hz": 10, "frames": frames}))
    return clip
