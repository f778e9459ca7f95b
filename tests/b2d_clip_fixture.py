"""A clip in the real Bench2Drive format for data tests: a Bench2Drive-named folder,
`anno/%05d.json.gz` with Bench2Drive's keys in CARLA's left-handed world (x east, y south)
with the ego's heading as CARLA's compass `theta` (0 = north = CARLA -y, clockwise), and
1600 x 900 JPEGs at quality 20 from the six rgb_* cameras. No meta.json, no extras.

The ego drives north at a constant speed, then (from `turn_at`) turns right at a constant
yaw rate, so its poses and future waypoints are known (`ego_pose`). Quirks of real clips:
the ego's box is element 0, the compass is NaN on `nan_frames`, a parked vehicle (`state:
static`) records a junk speed and a few centimetres of jitter; a lead vehicle, a walker, a
red traffic light and a stop sign complete the boxes.
"""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path

import cv2
import numpy as np

CAMS = ("rgb_front", "rgb_front_left", "rgb_front_right", "rgb_back", "rgb_back_left", "rgb_back_right")
# Bench2Drive's mounts (x forward, y right, z up; yaw and fov in degrees)
MOUNTS = {"CAM_FRONT": (0.80, 0.00, 1.60, 0, 70), "CAM_FRONT_LEFT": (0.27, -0.55, 1.60, -55, 70),
          "CAM_FRONT_RIGHT": (0.27, 0.55, 1.60, 55, 70), "CAM_BACK": (-2.00, 0.00, 1.60, 180, 110),
          "CAM_BACK_LEFT": (-0.32, -0.55, 1.60, -110, 70), "CAM_BACK_RIGHT": (-0.32, 0.55, 1.60, 110, 70)}
NAME = "SignalizedJunctionRightTurn_Town03_Route1234_Weather7"
START = (100.0, 200.0)  # CARLA world metres
WIDTH, HEIGHT, QUALITY = 1600, 900, 20
EGO_EXTENT = [2.44, 1.06, 0.76]
PARKED = (START[0] + 3.5, START[1] - 20.0)  # on the right of the northbound road
LEAD_GAP = 15.0  # m ahead of the ego, same speed


def ego_pose(i: int, speed: float = 4.0, turn_at: int | None = 10, yaw_rate: float = 0.4,
             hz: float = 10.0) -> tuple[float, float, float]:
    """(x, y, CARLA yaw) at frame i: north (yaw -pi/2, along -y) from START, from frame
    `turn_at` on an arc to the right (yaw growing: clockwise seen from above)."""
    yaw0 = -math.pi / 2
    x0, y0 = START
    if turn_at is None or i <= turn_at:
        return x0, y0 - speed * i / hz, yaw0
    ys = y0 - speed * turn_at / hz
    dt = (i - turn_at) / hz
    r, yaw = speed / yaw_rate, yaw0 + yaw_rate * dt
    # d/dt (x, y) = speed (cos yaw, sin yaw)
    return x0 + r * (math.sin(yaw) - math.sin(yaw0)), ys - r * (math.cos(yaw) - math.cos(yaw0)), yaw


def compass_of(yaw: float) -> float:
    """CARLA's compass in [0, 2 pi) of a CARLA yaw: compass = yaw + pi/2."""
    return (yaw + math.pi / 2) % (2 * math.pi)


def _pose_matrix(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, z], [0, 0, 0, 1.0]])


def _box(cls: str, actor_id: int, type_id: str, x: float, y: float, yaw: float, extent: list[float],
         speed: float, ego_xy: tuple[float, float], matrix_key: str, **extra) -> dict:
    return {"class": cls, "id": actor_id, "type_id": type_id, "location": [x, y, 0.0],
            "rotation": [0.0, 0.0, math.degrees(yaw)], "center": [x, y, extent[2]], "extent": extent,
            "speed": speed, "distance": math.dist((x, y), ego_xy),
            matrix_key: np.linalg.inv(_pose_matrix(x, y, 0.0, yaw)).tolist(), **extra}


def _sensors(x: float, y: float, yaw: float) -> dict:
    out = {}
    ego2world = _pose_matrix(x, y, 0.0, yaw)
    for name, (mx, my, mz, myaw, fov) in MOUNTS.items():
        f = WIDTH / (2 * math.tan(math.radians(fov) / 2))
        cam2ego = _pose_matrix(mx, my, mz, math.radians(myaw))
        out[name] = {"intrinsic": [[f, 0, WIDTH / 2], [0, f, HEIGHT / 2], [0, 0, 1]],
                     "cam2ego": cam2ego.tolist(), "world2cam": np.linalg.inv(ego2world @ cam2ego).tolist(),
                     "location": [x + mx, y + my, mz], "rotation": [0.0, 0.0, math.degrees(yaw) + myaw],
                     "image_size_x": WIDTH, "image_size_y": HEIGHT, "fov": fov}
    return out


def anno_record(i: int, speed: float, turn_at: int | None, yaw_rate: float, nan: bool) -> dict:
    x, y, yaw = ego_pose(i, speed, turn_at, yaw_rate)
    turning = turn_at is not None and i > turn_at
    tx, ty, _ = ego_pose(i + 30, speed, turn_at, yaw_rate)
    fx, fy, _ = ego_pose(i + 60, speed, turn_at, yaw_rate)
    lx, ly, lyaw = ego_pose(i + round(LEAD_GAP / speed * 10), speed, turn_at, yaw_rate)
    acc = speed * yaw_rate if turning else 0.0
    boxes = [
        _box("ego_vehicle", 2391, "vehicle.lincoln.mkz_2020", x, y, yaw, EGO_EXTENT, speed, (x, y), "world2ego",
             state="dynamic"),
        # parked: Bench2Drive records a speed that means nothing, and the pose jitters
        _box("vehicle", 2402, "vehicle.audi.tt", PARKED[0] + 0.02 * (i % 2), PARKED[1], -math.pi / 2,
             [2.09, 1.0, 0.69], 3.7, (x, y), "world2vehicle", state="static"),
        _box("vehicle", 2403, "vehicle.tesla.model3", lx, ly, lyaw, [2.4, 1.08, 0.74], speed, (x, y), "world2vehicle",
             state="dynamic"),
        _box("walker", 2410, "walker.pedestrian.0001", START[0] - 6.0 + 0.14 * i, START[1] - 40.0, 0.0,
             [0.19, 0.19, 0.93], 1.4, (x, y), "world2ped"),
        _box("traffic_light", 2420, "traffic.traffic_light", START[0] + 5.0, START[1] - 30.0, math.pi / 2,
             [0.4, 0.4, 2.5], 0.0, (x, y), "world2sign", state="red", affects_ego=True),
        _box("traffic_sign", 2421, "traffic.stop", START[0] + 5.0, START[1] - 33.0, math.pi / 2,
             [0.3, 0.3, 1.2], 0.0, (x, y), "world2sign", affects_ego=False),
    ]
    return {
        "x": x, "y": y, "theta": float("nan") if nan else compass_of(yaw), "speed": speed,
        "acceleration": [-acc * math.sin(yaw), acc * math.cos(yaw), 0.0],
        "angular_velocity": [0.0, 0.0, math.degrees(yaw_rate) if turning else 0.0],
        "throttle": 0.4, "steer": 0.2 if turning else 0.0, "brake": 0.0, "reverse": False,
        "x_command_far": fx, "y_command_far": fy, "command_far": 2,
        "x_command_near": tx, "y_command_near": ty, "command_near": 2 if turning else 4,
        "x_target": tx, "y_target": ty, "next_command": 4,
        "should_brake": 0, "only_ap_brake": 0,
        "weather": {"cloudiness": 10.0, "precipitation": 0.0, "precipitation_deposits": 0.0, "wind_intensity": 5.0,
                    "sun_azimuth_angle": 90.0, "sun_altitude_angle": 45.0, "fog_density": 0.0, "wetness": 0.0},
        "sensors": _sensors(x, y, yaw),
        "bounding_boxes": boxes,
    }


def camera_jpeg(k: int) -> bytes:
    """One 1600 x 900 frame of camera k at quality 20 (a gradient; the camera's index in red)."""
    img = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    img[:, :, 0] = np.linspace(0, 255, WIDTH, dtype=np.float32)[None].astype(np.uint8)
    img[:, :, 2] = 40 * k
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, QUALITY])
    assert ok
    return buf.tobytes()


def write_b2d_clip(root: Path, name: str = NAME, frames: int = 31, speed: float = 4.0, turn_at: int | None = 10,
                   yaw_rate: float = 0.4, nan_frames: tuple[int, ...] = (7,), images: bool = True) -> Path:
    """Write the clip under root/name; `images=False` leaves the cameras out (annotation-only tests)."""
    clip = Path(root) / name
    (clip / "anno").mkdir(parents=True)
    for i in range(frames):
        with gzip.open(clip / "anno" / f"{i:05d}.json.gz", "wt", encoding="utf-8") as f:
            json.dump(anno_record(i, speed, turn_at, yaw_rate, i in nan_frames), f)  # NaN as Python writes it
    if images:
        for k, cam in enumerate(CAMS):
            d = clip / "camera" / cam
            d.mkdir(parents=True)
            jpeg = camera_jpeg(k)
            for i in range(frames):
                (d / f"{i:05d}.jpg").write_bytes(jpeg)
    return clip
