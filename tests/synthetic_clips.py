"""Small synthetic clips in the Bench2Drive layout, for the target tests.

A road strip follows the ego's path (straight stretches and turns), vehicles drive or park
along it, walkers stand beside it. Each frame gets an ego-centred BEV render
(`camera/rgb_top_down`), its class map (`camera/bev_semantic`, ids of docs/data_format.md),
a crude front view (`camera/rgb_front`), the annotation (`anno`) and `meta.json`. The BEV is
drawn with the conventions the warp assumes (views.py), from world geometry, so the warp can
be checked against an independent renderer.
"""

from __future__ import annotations

import gzip
import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from deepsight.conventions import BEV_CLASSES, MARKING, ROAD, ROUTE, SIDEWALK, VEHICLE
from deepsight.conventions import EGO_CLASS as EGO
from deepsight.conventions import WALKER_CLASS as WALKER
from deepsight.geometry import box_corners


@dataclass
class SyntheticWorld:
    path: np.ndarray  # [M, 3] ego poses x, y, yaw at 10 Hz (the road follows them)
    vehicles: np.ndarray  # [V, 5] arc start (m), lateral offset (m), speed (m/s), length, width
    walkers: np.ndarray  # [W, 2] world x, y
    colours: dict[int, tuple[int, int, int]]  # class -> RGB of the top-down render


def make_world(frames: int, seed: int, vehicles: int | None = None) -> SyntheticWorld:
    """A route with random turns, traffic and walkers; `vehicles` fixes the traffic count."""
    rng = np.random.default_rng(seed)
    speed = rng.uniform(4.0, 9.0)
    n = frames + 400  # the road extends beyond the clip at both ends (for the BEV view)
    yaw_rate = np.zeros(n)
    i = 0
    while i < n:  # piecewise: straight or a turn of random sign
        seg = int(rng.integers(20, 60))
        yaw_rate[i:i + seg] = rng.choice([0.0, 0.0, 1.0, -1.0]) * rng.uniform(0.05, 0.25)
        i += seg
    yaw = np.cumsum(yaw_rate) * 0.1 + rng.uniform(-np.pi, np.pi)
    xy = np.cumsum(np.stack([np.cos(yaw), np.sin(yaw)], 1) * speed * 0.1, axis=0)
    path = np.concatenate([xy, yaw[:, None]], 1)
    nv = int(rng.integers(0, 7)) if vehicles is None else vehicles
    arc_total = speed * 0.1 * n
    veh = np.stack([rng.uniform(0.1, 0.9, nv) * arc_total, rng.choice([-1.75, 1.75], nv),
                    rng.choice([0.0, 1.0], nv) * rng.uniform(2.0, 8.0, nv),
                    rng.uniform(4.0, 5.5, nv), rng.uniform(1.8, 2.2, nv)], 1) if nv else np.zeros((0, 5))
    nw = int(rng.integers(0, 4))
    idx = rng.integers(0, n, nw)
    side = rng.choice([-1.0, 1.0], nw) * rng.uniform(5.5, 7.0, nw)
    walk = path[idx, :2] + side[:, None] * np.stack([-np.sin(path[idx, 2]), np.cos(path[idx, 2])], 1)
    tint = rng.uniform(0.75, 1.15)
    colours = {0: (70, 110, 70), ROAD: (80, 80, 80), MARKING: (230, 230, 230), ROUTE: (70, 90, 150),
               EGO: (200, 30, 200), WALKER: (240, 160, 40), SIDEWALK: (150, 140, 130)}
    colours = {k: tuple(int(min(255, c * tint)) for c in v) for k, v in colours.items()}
    return SyntheticWorld(path, veh, walk, colours)


def _arc(path: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1))])


def vehicle_boxes(world: SyntheticWorld, t: float) -> list[tuple[float, float, float, float, float, bool]]:
    """(x, y, yaw, length, width, moving) of every vehicle at time t (s)."""
    arc = _arc(world.path)
    out = []
    for s0, lat, v, length, width in world.vehicles:
        s = np.clip(s0 + v * t, 0, arc[-1])
        x, y = np.interp(s, arc, world.path[:, 0]), np.interp(s, arc, world.path[:, 1])
        i = min(int(np.searchsorted(arc, s)), len(arc) - 1)
        yaw = world.path[i, 2]
        out.append((x - lat * np.sin(yaw), y + lat * np.cos(yaw), yaw, length, width, v > 0))
    return out


def world_to_pixel(points: np.ndarray, pose: np.ndarray, mpp: float, ego_pixel: tuple[float, float]) -> np.ndarray:
    """World points [N, 2] -> BEV (col, row) [N, 2] around `pose` (x, y, yaw)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    d = points - pose[:2]
    ex, ey = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    return np.stack([ego_pixel[1] + ey / mpp, ego_pixel[0] - ex / mpp], 1)


SHIFT = 4  # cv2 fixed-point bits: draw with 1/16 px precision


def _fx(px: np.ndarray) -> np.ndarray:
    return np.round(px * (1 << SHIFT)).astype(np.int32)


def render_bev(world: SyntheticWorld, frame: int, size: int = 128, mpp: float = 0.5,
               ego_pixel: tuple[float, float] = (64, 64)) -> tuple[np.ndarray, np.ndarray]:
    """RGB [S, S, 3] and class ids [S, S] around the ego at `frame`."""
    pose = world.path[200 + frame]
    sem = np.zeros((size, size), np.uint8)
    near = world.path[max(0, 200 + frame - 150): 200 + frame + 150]  # the road within view
    right = np.stack([-np.sin(near[:, 2]), np.cos(near[:, 2])], 1)  # unit normals [N, 2]
    pts = _fx(world_to_pixel(near[:, :2], pose, mpp, ego_pixel))
    for cls, width_m in ((SIDEWALK, 13.0), (ROAD, 8.0)):
        cv2.polylines(sem, [pts], False, cls, max(1, round(width_m / mpp)), cv2.LINE_8, SHIFT)
    for off in (-3.8, 3.8, 0.0):  # edge lines and the centre line
        line = _fx(world_to_pixel(near[:, :2] + off * right, pose, mpp, ego_pixel))
        cv2.polylines(sem, [line], False, MARKING, 1, cv2.LINE_8, SHIFT)
    for x, y, yaw, length, width, _ in vehicle_boxes(world, frame / 10):
        cv2.fillPoly(sem, [_fx(world_to_pixel(box_corners(x, y, yaw, length, width), pose, mpp, ego_pixel))],
                     VEHICLE, cv2.LINE_8, SHIFT)
    for wx, wy in world.walkers:
        cv2.fillPoly(sem, [_fx(world_to_pixel(box_corners(wx, wy, 0.0, 0.8, 0.8), pose, mpp, ego_pixel))],
                     WALKER, cv2.LINE_8, SHIFT)
    cv2.fillPoly(sem, [_fx(world_to_pixel(box_corners(*pose, 4.6, 2.0), pose, mpp, ego_pixel))], EGO,
                 cv2.LINE_8, SHIFT)
    rgb = np.zeros((size, size, 3), np.uint8)
    for cls, col in world.colours.items():
        rgb[sem == cls] = col
    rgb[sem == VEHICLE] = (200, 60, 50)
    return rgb, sem


def render_front(world: SyntheticWorld, frame: int, size: tuple[int, int] = (72, 128)) -> np.ndarray:
    """A crude pinhole view (70 degree FoV, camera 1.6 m up): sky, ground, the road ahead as
    horizontal strokes, vehicles as blocks (RGB [H, W, 3])."""
    h, w = size
    img = np.zeros((h, w, 3), np.uint8)
    img[: h // 2] = (135, 190, 235)
    img[h // 2:] = world.colours[0]
    pose = world.path[200 + frame]
    f = w / 2 / np.tan(np.radians(35))
    c, s = np.cos(pose[2]), np.sin(pose[2])

    def ego(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = p - pose[:2]
        return c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]

    ex, ey = ego(world.path[200 + frame + 5: 200 + frame + 150, :2])
    for e_x, e_y in zip(ex[ex > 1.0], ey[ex > 1.0], strict=True):
        v = h / 2 + f * 1.6 / e_x
        if v < h:
            u0, u1 = w / 2 + f * (e_y - 4.0) / e_x, w / 2 + f * (e_y + 4.0) / e_x
            cv2.line(img, (int(u0), int(v)), (int(u1), int(v)), world.colours[ROAD], 2)
    for x, y, _, _, width, _ in vehicle_boxes(world, frame / 10):
        vx, vy = ego(np.array([x, y]))
        if vx > 2.0:
            u, v = w / 2 + f * vy / vx, h / 2 + f * 1.6 / vx
            hw, hh = f * width / 2 / vx, f * 1.5 / vx
            cv2.rectangle(img, (int(u - hw), int(v - 2 * hh)), (int(u + hw), int(v)), (200, 60, 50), -1)
    return img


def write_clip(root: Path, route: int = 0, frames: int = 40, seed: int = 0, weather: int = 0,
               vehicles: int | None = None, size: int = 128, mpp: float = 0.5, with_meta: bool = True) -> Path:
    """Write one clip `SyntheticDrive_Synthetic_Route<route>_Weather<weather>` under `root`."""
    world = make_world(frames, seed, vehicles)
    clip = Path(root) / f"SyntheticDrive_Synthetic_Route{route}_Weather{weather}"
    for sub in ("anno", "camera/rgb_top_down", "camera/bev_semantic", "camera/rgb_front"):
        (clip / sub).mkdir(parents=True, exist_ok=True)
    ego_pixel = (size // 2, size // 2)
    for i in range(frames):
        rgb, sem = render_bev(world, i, size, mpp, ego_pixel)
        cv2.imwrite(str(clip / "camera/rgb_top_down" / f"{i:05d}.jpg"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                    [cv2.IMWRITE_JPEG_QUALITY, 95])
        cv2.imwrite(str(clip / "camera/bev_semantic" / f"{i:05d}.png"), sem)
        cv2.imwrite(str(clip / "camera/rgb_front" / f"{i:05d}.jpg"),
                    cv2.cvtColor(render_front(world, i), cv2.COLOR_RGB2BGR))
        with gzip.open(clip / "anno" / f"{i:05d}.json.gz", "wt") as f:
            json.dump(_anno(world, i), f)
    if with_meta:
        meta = {"scenario": "SyntheticDrive", "route_id": route, "seed": seed, "weather_id": weather,
                "town": "Synthetic", "hz": 10, "frames": frames,
                "cameras": {"front": {"width": 128, "height": 72, "fov": 70}},
                "bev": {"size": size, "meters_per_pixel": mpp, "ego_pixel": list(ego_pixel)},
                "bev_classes": {str(i): name for i, name in BEV_CLASSES.items()}}
        (clip / "meta.json").write_text(json.dumps(meta))
    return clip


def _anno(world: SyntheticWorld, i: int) -> dict:
    x, y, yaw = (float(v) for v in world.path[200 + i])
    speed = float(np.linalg.norm(world.path[201 + i, :2] - world.path[200 + i, :2]) * 10)
    tx, ty = (float(v) for v in world.path[230 + i, :2])
    boxes = [{"class": "ego_vehicle", "id": 0, "type_id": "vehicle.ego", "location": [x, y, 0.0],
              "rotation": [0.0, 0.0, float(np.degrees(yaw))], "center": [x, y, 0.8],
              "extent": [2.3, 1.0, 0.8], "speed": speed, "distance": 0.0}]
    for k, (bx, by, byaw, length, width, moving) in enumerate(vehicle_boxes(world, i / 10)):
        boxes.append({"class": "vehicle", "id": 100 + k, "type_id": "vehicle.synthetic",
                      "state": "dynamic" if moving else "static", "location": [float(bx), float(by), 0.0],
                      "rotation": [0.0, 0.0, float(np.degrees(byaw))], "center": [float(bx), float(by), 0.8],
                      "extent": [float(length) / 2, float(width) / 2, 0.8], "speed": 0.0,
                      "distance": float(np.hypot(bx - x, by - y))})
    for k, (wx, wy) in enumerate(world.walkers):
        boxes.append({"class": "walker", "id": 500 + k, "type_id": "walker.synthetic",
                      "location": [float(wx), float(wy), 0.0], "rotation": [0.0, 0.0, 0.0],
                      "center": [float(wx), float(wy), 0.9], "extent": [0.4, 0.4, 0.9], "speed": 0.0,
                      "distance": float(np.hypot(wx - x, wy - y))})
    return {"x": x, "y": y, "theta": yaw, "speed": speed, "acceleration": [0.0, 0.0, 0.0],
            "angular_velocity": [0.0, 0.0, 0.0], "throttle": 0.5, "steer": 0.0, "brake": 0.0, "reverse": False,
            "x_command_near": tx, "y_command_near": ty, "command_near": 4, "x_command_far": tx,
            "y_command_far": ty, "command_far": 4, "x_target": tx, "y_target": ty, "next_command": 4,
            "should_brake": 0, "only_ap_brake": 0, "weather": 0, "bounding_boxes": boxes}
