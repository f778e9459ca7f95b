"""The embedded world's sensors: six pinhole cameras on Bench2Drive's mounts and two BEVs.

`SensorSuite(cfg).reset(geometry, weather)` once per route, then
`render(snapshot, which)` per step gives RGB uint8 [H, W, 3] per camera, `rgb_top_down`
RGB uint8 [S, S, 3] and `bev_semantic` uint8 [S, S] (class ids of `deepsight.conventions.BEV_CLASSES`).

Frames and matrices, as Bench2Drive stores them:
- world and ego frames: x forward, y right, z up (CARLA's left-handed frame; state.py).
- `cam2ego` maps a point in the camera's own frame (x forward, y right, z up, Unreal
  style) to the ego frame; `world2cam` maps world points into that camera frame.
  Projection swaps to the optical frame first, (x, y, z) -> (y, -z, x), then applies
  `intrinsic` (fx = fy = W / (2 tan(fov/2)), principal point (W/2, H/2)); `project`
  does exactly this.

How a frame is drawn (all OpenCV, painter's order):
1. sky gradient and ground colour, precomputed per camera at `reset`;
2. the ground plane (grass, shoulders, sidewalks, road, markings, stop lines), which is
   one world-aligned texture rasterised at `reset` and warped per step by the plane's
   homography into the rows below the horizon (the cameras have no pitch or roll, so the
   horizon is the row cy). Rows far away sample coarser levels of a Gaussian pyramid of
   the texture, so distant dashes do not alias;
3. actors as shaded 3-D boxes (a car is body, cabin and two axles; a light is pole,
   housing and lamps; ...): back faces culled, faces clipped at the near plane (a box
   partly behind the camera is cut, never smeared across the image), then drawn far to
   near: actors by the distance from the camera to their box, faces of one actor by the
   distance to the face centre.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import cv2
import numpy as np

from deepsight.config import from_dict
from deepsight.sim.bev import (
    STOP_LINE_WIDTH,
    BevConfig,
    BevRenderer,
    MapError,
    lane_quads,
    light_state,
    map_bounds,
    map_lines,
)
from deepsight.sim.state import (
    BARRIER,
    CAR,
    CONE,
    EMERGENCY,
    STOP_SIGN,
    TRAFFIC_LIGHT,
    TRUCK,
    WALKER,
    Actor,
    MapGeometry,
    Snapshot,
    Weather,
)


@dataclass(frozen=True)
class CameraMount:
    """Mount on the ego (metres, x forward, y right, z up; yaw and fov in degrees)."""

    x: float
    y: float
    z: float
    yaw: float
    fov: float


# Bench2Drive's six cameras (shared/reference/bench2drive.md).
CAMERA_MOUNTS: dict[str, CameraMount] = {
    "CAM_FRONT": CameraMount(0.80, 0.00, 1.60, 0.0, 70.0),
    "CAM_FRONT_LEFT": CameraMount(0.27, -0.55, 1.60, -55.0, 70.0),
    "CAM_FRONT_RIGHT": CameraMount(0.27, 0.55, 1.60, 55.0, 70.0),
    "CAM_BACK": CameraMount(-2.00, 0.00, 1.60, 180.0, 110.0),
    "CAM_BACK_LEFT": CameraMount(-0.32, -0.55, 1.60, -110.0, 70.0),
    "CAM_BACK_RIGHT": CameraMount(-0.32, 0.55, 1.60, 110.0, 70.0),
}
CAMERAS = tuple(CAMERA_MOUNTS)
BEV_SENSORS = ("rgb_top_down", "bev_semantic")
SENSORS = CAMERAS + BEV_SENSORS

# Camera frame (x forward, y right, z up) -> optical frame (x right, y down, z forward).
CAM_TO_OPTICAL = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


@dataclass
class SensorConfig:
    """Sensor settings (mirrored by conf/sensors/default.yaml)."""

    width: int = 140  # camera image width (multiples of 28 suit Qwen2.5-VL's patch merger)
    height: int = 84
    cameras: tuple[str, ...] = CAMERAS  # which cameras exist (a subset of CAMERA_MOUNTS)
    near_m: float = 0.1  # near clipping plane
    far_m: float = 120.0  # actors beyond this distance are not drawn
    texture_m_per_px: float = 0.1  # ground texture resolution (finest pyramid level)
    texture_max_px: int = 8192  # the texture's longest side; coarser m/px for huge maps
    antialias: bool = True  # anti-aliased actor edges
    siren_period_s: float = 0.4  # an emergency vehicle's two siren lights swap every half period
    bev: BevConfig = field(default_factory=BevConfig)

    def __post_init__(self) -> None:
        if isinstance(self.bev, dict):
            self.bev = from_dict(BevConfig, self.bev, "sensors.bev")
        self.cameras = tuple(self.cameras)
        bad = [c for c in self.cameras if c not in CAMERA_MOUNTS]
        if bad:
            raise ValueError(f"sensors.cameras: unknown cameras {bad} (known: {list(CAMERA_MOUNTS)})")
        if self.width < 8 or self.height < 8:
            raise ValueError(f"sensors: width/height must be >= 8, got {self.width} x {self.height}")
        if not 0 < self.near_m < self.far_m:
            raise ValueError(f"sensors: need 0 < near_m < far_m, got {self.near_m}, {self.far_m}")
        if self.texture_m_per_px <= 0 or self.siren_period_s <= 0:
            raise ValueError("sensors: texture_m_per_px and siren_period_s must be positive")


# ---------------------------------------------------------------- poses and projection


def pose_matrix(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    """4x4 local -> world for a pose with yaw (radians, from +x toward +y) and no pitch/roll."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0, x], [s, c, 0.0, y], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]])


def invert_rigid(m: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 rigid transform."""
    out = np.eye(4)
    out[:3, :3] = m[:3, :3].T
    out[:3, 3] = -m[:3, :3].T @ m[:3, 3]
    return out


def ego2world(ego: Actor) -> np.ndarray:
    """4x4 ego frame -> world (the ego frame sits at the ego box centre, on the road)."""
    return pose_matrix(ego.x, ego.y, ego.z, ego.yaw)


def cam2ego(mount: CameraMount) -> np.ndarray:
    """4x4 camera frame (x forward, y right, z up) -> ego frame."""
    return pose_matrix(mount.x, mount.y, mount.z, math.radians(mount.yaw))


def world2cam(ego: Actor, cam_to_ego: np.ndarray) -> np.ndarray:
    """4x4 world -> camera frame at this step's ego pose (Bench2Drive's per-frame `world2cam`)."""
    return invert_rigid(ego2world(ego) @ cam_to_ego)


def intrinsic(width: int, height: int, fov_deg: float) -> np.ndarray:
    """3x3 pinhole intrinsics as CARLA builds them from the horizontal field of view."""
    f = width / (2.0 * math.tan(math.radians(fov_deg) / 2.0))
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def project(points: np.ndarray, K: np.ndarray, world_to_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points [N, 3] -> (pixels [N, 2] as (u, v), depth [N] along the optical axis).
    Pixels of points with depth <= 0 are meaningless; check the depth."""
    p = np.asarray(points, dtype=np.float64) @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
    q = p @ CAM_TO_OPTICAL.T
    z = q[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (q @ K.T)[:, :2] / z[:, None]
    return uv, z


# ---------------------------------------------------------------- colours


def _rgb(bgr: tuple[int, int, int]) -> np.ndarray:
    return np.array(bgr[::-1], dtype=np.float64)


def _mix(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    return a * (1 - t) + np.asarray(b, dtype=np.float64) * t


def _u8(c: np.ndarray) -> tuple[int, int, int]:
    return tuple(int(v) for v in np.clip(np.round(c), 0, 255))


# Fixed colours (RGB) of parts whose colour means something (signs, lights, sirens, cones).
SIGN_RED = np.array([200.0, 25.0, 30.0])
WHITE = np.array([235.0, 235.0, 235.0])
CONE_ORANGE = np.array([250.0, 110.0, 10.0])
POLE_GREY = np.array([90.0, 92.0, 96.0])
HOUSING = np.array([35.0, 35.0, 38.0])
GLASS = np.array([40.0, 55.0, 70.0])
TYRE = np.array([25.0, 25.0, 25.0])
SKIN = np.array([205.0, 160.0, 130.0])
TROUSERS = np.array([45.0, 50.0, 80.0])
LAMP_ON = {"red": np.array([255.0, 40.0, 30.0]), "yellow": np.array([255.0, 210.0, 0.0]),
           "green": np.array([30.0, 255.0, 90.0])}
LAMP_ORDER = ("red", "yellow", "green")  # top to bottom
SIREN_ON = (np.array([255.0, 30.0, 30.0]), np.array([40.0, 80.0, 255.0]))  # left, right
SUN = np.array([-0.35, -0.45, 0.82]) / np.linalg.norm([-0.35, -0.45, 0.82])

# Box corners: index 4*iz + 2*iy + ix, sign -1 for index bit 0 and +1 for 1.
_SIGNS = np.array([[2 * ix - 1, 2 * iy - 1, 2 * iz - 1] for iz in (0, 1) for iy in (0, 1) for ix in (0, 1)],
                  dtype=np.float64)
# Faces as corner cycles: +x, -x, +y, -y, +z, -z.
_FACES = np.array([[1, 3, 7, 5], [0, 2, 6, 4], [2, 3, 7, 6], [0, 1, 5, 4], [4, 5, 7, 6], [0, 1, 3, 2]])
_FACE_NORMALS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)


@dataclass
class _Boxes:
    """All actor boxes of one step in world coordinates."""

    corners: np.ndarray  # [B, 8, 3]
    normals: np.ndarray  # [B, 6, 3] world face normals
    colors: list  # [B][6] shaded RGB colours as int lists (OpenCV colours)
    actor: np.ndarray  # [B] index of the owning actor
    lo: np.ndarray  # [B, 3] box min corner in its actor's frame
    hi: np.ndarray  # [B, 3] box max corner
    hull_centre: np.ndarray  # [A, 3] per actor: its hull (bounding box of its parts), actor frame
    hull_half: np.ndarray  # [A, 3]
    actor_pos: np.ndarray  # [A, 3]
    actor_yaw: np.ndarray  # [A]
    # Pairs of boxes of one actor and the plane that separates them (axis -1: none).
    pair_i: np.ndarray  # [P]
    pair_j: np.ndarray  # [P]
    pair_axis: np.ndarray  # [P] 0/1/2 in the actor frame
    pair_plane: np.ndarray  # [P] the separating coordinate
    pair_i_lower: np.ndarray  # [P] box i lies on the low side of the plane


def _part(boxes: list, centre, half, color, emissive: bool = False) -> None:
    """Append a box in the actor frame (centre and half sizes in metres, z from the actor's
    bottom); `color` is one RGB or [6, 3] per face (+x, -x, +y, -y, +z, -z)."""
    boxes.append((np.asarray(centre, float), np.asarray(half, float), np.asarray(color, float), emissive))


def _actor_parts(a: Actor, snapshot: Snapshot, brightness: float, siren_period: float) -> list:
    """The boxes an actor is drawn with, in its own frame."""
    L, W, H = max(a.length, 0.05), max(a.width, 0.05), max(a.height, 0.05)
    body = _rgb(a.color)  # the world has tinted it already (state.Actor.color)
    dim = brightness
    parts: list = []
    if a.kind in (CAR, EMERGENCY):
        van = a.kind == EMERGENCY
        z_body, z_cab = 0.22 * H, (0.55 if van else 0.58) * H
        _part(parts, (0, 0, (z_body + z_cab) / 2), (L / 2, W / 2, (z_cab - z_body) / 2), body)
        cab_len = 0.62 * L if van else 0.45 * L
        cab_x = -0.12 * L if van else -0.08 * L
        cab = np.tile(GLASS * dim, (6, 1))
        cab[4] = body  # the roof
        if van:
            cab[1] = cab[2] = cab[3] = body  # a van's box: glass only at the windscreen
        _part(parts, (cab_x, 0, (z_cab + H) / 2), (cab_len / 2, 0.46 * W, (H - z_cab) / 2), cab)
        for ax in (0.32 * L, -0.32 * L):
            _part(parts, (ax, 0, z_body / 2), (0.13 * L, 0.47 * W, z_body / 2), TYRE * dim)
        if van:
            # which of the two lights is on (+1e-6: t = k * 0.1 s must not fall just short of a switch)
            phase = int(math.floor(snapshot.t / (siren_period / 2) + 1e-6)) % 2
            for k, side in enumerate((-1, 1)):
                lit = a.siren and phase == k
                color = SIREN_ON[k] if lit else SIREN_ON[k] * 0.35 * dim
                _part(parts, (cab_x + 0.1 * L, side * 0.22 * W, H + 0.08), (0.12, 0.2 * W, 0.08), color, lit)
    elif a.kind == TRUCK:
        z0 = 0.2 * H
        cab_len = min(2.2, 0.3 * L)
        _part(parts, (-cab_len / 2 - 0.05, 0, (z0 + H) / 2), ((L - cab_len) / 2 - 0.05, W / 2, (H - z0) / 2), body)
        cab = np.tile(body * 0.85, (6, 1))
        cab[0] = GLASS * dim  # the windscreen
        _part(parts, (L / 2 - cab_len / 2, 0, (z0 + 0.75 * H) / 2), (cab_len / 2, 0.48 * W, (0.75 * H - z0) / 2), cab)
        for ax in (0.35 * L, -0.3 * L):
            _part(parts, (ax, 0, z0 / 2), (0.1 * L, 0.47 * W, z0 / 2), TYRE * dim)
    elif a.kind == WALKER:
        _part(parts, (0, 0, 0.235 * H), (0.25 * L, 0.3 * W, 0.235 * H), TROUSERS * dim)
        _part(parts, (0, 0, 0.65 * H), (0.5 * L, 0.5 * W, 0.18 * H), body)
        _part(parts, (0, 0, 0.915 * H), (0.22 * L, 0.22 * W, 0.085 * H), SKIN * dim)
    elif a.kind == CONE:
        o, w = CONE_ORANGE * dim, WHITE * dim
        _part(parts, (0, 0, 0.03 * H), (L / 2, W / 2, 0.03 * H), o)
        _part(parts, (0, 0, 0.28 * H), (0.33 * L, 0.33 * W, 0.22 * H), o)
        _part(parts, (0, 0, 0.575 * H), (0.25 * L, 0.25 * W, 0.075 * H), w)
        _part(parts, (0, 0, 0.825 * H), (0.16 * L, 0.16 * W, 0.175 * H), o)
    elif a.kind == BARRIER:
        z0 = 0.3 * H
        _part(parts, (0, 0, (z0 + H) / 2), (L / 2, W / 2, (H - z0) / 2), body)
        for sx in (-1, 1):  # feet at the two ends of the long side
            if L >= W:
                _part(parts, (sx * 0.42 * L, 0, z0 / 2), (0.06 * L, W / 2, z0 / 2), POLE_GREY * dim)
            else:
                _part(parts, (0, sx * 0.42 * W, z0 / 2), (L / 2, 0.06 * W, z0 / 2), POLE_GREY * dim)
    elif a.kind == TRAFFIC_LIGHT:
        state = light_state(snapshot, a.id)
        hh = min(0.9, 0.4 * H)  # housing height
        _part(parts, (0, 0, (H - hh) / 2), (0.08, 0.08, (H - hh) / 2), POLE_GREY * dim)
        _part(parts, (0, 0, H - hh / 2), (0.16, 0.18, hh / 2), HOUSING * dim)
        r = min(0.12, hh / 7)
        for k, name in enumerate(LAMP_ORDER):
            lit = name == state
            color = LAMP_ON[name] if lit else LAMP_ON[name] * 0.22 * dim
            z = H - hh / 2 + (1 - k) * hh * 0.3
            for sx in (-1, 1):  # lamps on both faces: a light is seen from either approach
                _part(parts, (sx * 0.19, 0, z), (0.03, r, r), color, lit)  # touching the housing
    elif a.kind == STOP_SIGN:
        plate = min(0.75, 0.35 * H)
        _part(parts, (0, 0, (H - plate) / 2), (0.04, 0.04, (H - plate) / 2), POLE_GREY * dim)
        _part(parts, (0, 0, H - plate / 2), (0.02, plate / 2, plate / 2), SIGN_RED * dim)
        for sx in (-1, 1):
            _part(parts, (sx * 0.03, 0, H - plate / 2), (0.01, plate * 0.32, plate * 0.08), WHITE * dim)
    else:
        raise MapError(f"actor {a.id}: unknown kind {a.kind!r} for the cameras")
    return parts


@dataclass
class _Template:
    """An actor's parts in its own frame, with the separating planes of its part pairs."""

    centre: np.ndarray  # [n, 3]
    half: np.ndarray  # [n, 3]
    colors: np.ndarray  # [n, 6, 3] RGB before shading
    emissive: np.ndarray  # [n] bool
    pair_i: np.ndarray  # [p] part indices
    pair_j: np.ndarray
    pair_axis: np.ndarray  # [p] 0/1/2, -1 when no axis separates the pair
    pair_plane: np.ndarray
    pair_i_lower: np.ndarray

    @classmethod
    def of(cls, parts: list) -> _Template:
        centre = np.array([p[0] for p in parts])
        half = np.array([p[1] for p in parts])
        colors = np.array([np.broadcast_to(p[2], (6, 3)) for p in parts])
        lo, hi = centre - half, centre + half
        # Parts of an actor touch but never interpenetrate, so each pair has a separating
        # plane normal to an axis of the actor frame; the camera's side of it orders the pair.
        ii, jj = np.triu_indices(len(parts), 1)
        eps = 1e-4
        i_low = hi[ii] <= lo[jj] + eps  # [p, 3]
        j_low = hi[jj] <= lo[ii] + eps
        sep = i_low | j_low
        axis = np.where(sep.any(1), np.argmax(sep, axis=1), -1)
        ax = np.maximum(axis, 0)
        i_lower = i_low[np.arange(len(ii)), ax]
        plane = np.where(i_lower, hi[ii, ax], hi[jj, ax])
        return cls(centre, half, colors, np.array([p[3] for p in parts]), ii, jj, axis, plane, i_lower)


def _template_key(a: Actor, snapshot: Snapshot, siren_period: float) -> tuple:
    """What an actor's parts depend on: its kind, size and colour, and its lit lamps."""
    lit: object = None
    if a.kind == TRAFFIC_LIGHT:
        lit = light_state(snapshot, a.id)
    elif a.kind == EMERGENCY:
        lit = a.siren and int(math.floor(snapshot.t / (siren_period / 2) + 1e-6)) % 2
    return (a.kind, a.length, a.width, a.height, tuple(a.color), lit)


def _build_boxes(snapshot: Snapshot, brightness: float, siren_period: float,
                 cache: dict[tuple, _Template]) -> _Boxes:
    """All parts of all actors in world coordinates; `cache` keeps templates across steps."""
    temps = []
    for a in snapshot.actors:
        key = _template_key(a, snapshot, siren_period)
        if key not in cache:
            cache[key] = _Template.of(_actor_parts(a, snapshot, brightness, siren_period))
        temps.append(cache[key])
    n_actors = len(snapshot.actors)
    if not temps:
        z, e = np.zeros((0, 3)), np.zeros(0, int)
        return _Boxes(np.zeros((0, 8, 3)), np.zeros((0, 6, 3)), [], e, z, z, z, z, z, np.zeros(0),
                      e, e, e, np.zeros(0), np.zeros(0, bool))
    counts = np.array([len(t.centre) for t in temps])
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])  # index of each actor's first box
    owner = np.repeat(np.arange(n_actors), counts)  # [B]
    centre = np.concatenate([t.centre for t in temps])  # [B, 3]
    half = np.concatenate([t.half for t in temps])
    color = np.concatenate([t.colors for t in temps])  # [B, 6, 3]
    emissive = np.concatenate([t.emissive for t in temps])
    pos = np.array([(a.x, a.y, a.z) for a in snapshot.actors])  # [A, 3]
    yaw = np.array([a.yaw for a in snapshot.actors])
    c, s = np.cos(yaw)[owner], np.sin(yaw)[owner]
    rot = np.zeros((len(owner), 3, 3))  # [B, 3, 3] actor frame -> world
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
    local = centre[:, None] + half[:, None] * _SIGNS  # [B, 8, 3]
    corners = np.einsum("bij,bkj->bki", rot, local) + pos[owner][:, None]
    normals = np.einsum("bij,fj->bfi", rot, _FACE_NORMALS)  # [B, 6, 3]
    # Lit by a fixed sun (ambient 0.55); emissive parts (lit lamps, sirens) are not shaded.
    shade = np.where(emissive[:, None], 1.0, 0.55 + 0.45 * np.clip(normals @ SUN, 0.0, None))
    colors = np.clip(np.round(color * shade[..., None]), 0, 255).astype(int).tolist()
    lo, hi = centre - half, centre + half
    hull_lo = np.full((n_actors, 3), np.inf)
    hull_hi = np.full((n_actors, 3), -np.inf)
    np.minimum.at(hull_lo, owner, lo)
    np.maximum.at(hull_hi, owner, hi)
    off = np.repeat(first, [len(t.pair_i) for t in temps])
    cat = np.concatenate
    return _Boxes(corners, normals, colors, owner, lo, hi, (hull_lo + hull_hi) / 2, (hull_hi - hull_lo) / 2,
                  pos, yaw, cat([t.pair_i for t in temps]) + off, cat([t.pair_j for t in temps]) + off,
                  cat([t.pair_axis for t in temps]), cat([t.pair_plane for t in temps]),
                  cat([t.pair_i_lower for t in temps]))


def _clip_near(poly: np.ndarray, near: float) -> np.ndarray:
    """Sutherland-Hodgman clip of an optical-frame polygon [n, 3] to depth >= near."""
    out = []
    n = len(poly)
    for i in range(n):
        p, q = poly[i], poly[(i + 1) % n]
        pin, qin = p[2] >= near, q[2] >= near
        if pin:
            out.append(p)
        if pin != qin:
            t = (near - p[2]) / (q[2] - p[2])
            out.append(p + t * (q - p))
    return np.array(out) if out else np.zeros((0, 3))


# ---------------------------------------------------------------- ground texture


class _GroundTexture:
    """The ground plane of a route as a world-aligned RGB texture and its pyramid."""

    LEVELS = 6

    def __init__(self, geometry: MapGeometry, weather: Weather, cfg: SensorConfig):
        x0, y0, x1, y1 = map_bounds(geometry, margin=30.0)
        res = max(cfg.texture_m_per_px, (x1 - x0) / cfg.texture_max_px, (y1 - y0) / cfg.texture_max_px)
        w, h = int(np.ceil((x1 - x0) / res)) + 1, int(np.ceil((y1 - y0) / res)) + 1
        b = weather.brightness
        self.ground = _rgb(weather.ground) * b
        road = _rgb(weather.road)
        marking = _rgb(weather.marking) * b
        colors = {"driving": road * b, "shoulder": _mix(road, (150, 150, 140), 0.25) * b,
                  "sidewalk": _mix(road, (200, 200, 195), 0.55) * b}
        # Texture pixel (col, row) <-> world (x0 + col * res, y0 + row * res).
        tex = np.empty((h, w, 3), np.uint8)
        tex[:] = _u8(self.ground)
        to_px = 1.0 / res
        shift = 3
        fix = 1 << shift

        def px(p: np.ndarray) -> np.ndarray:
            return np.round((p - (x0, y0)) * to_px * fix).astype(np.int32)

        for kind in ("shoulder", "sidewalk", "driving"):  # driving lanes win where they overlap
            color = _u8(colors[kind])
            for lane in geometry.lanes:
                if lane.kind == kind:
                    for q in px(lane_quads(lane)):
                        cv2.fillConvexPoly(tex, q, color, cv2.LINE_8, shift)
        # Faint, seeded grain (0.8 m blobs, +-6 levels) so the ground visibly moves past the
        # cameras; added with saturation in one OpenCV pass: tex + (grain + 128) - 128.
        rng = np.random.default_rng(1000 + int(weather.id))
        grain = np.clip(rng.normal(128.0, 6.0, ((h + 7) // 8, (w + 7) // 8)), 0, 255).astype(np.uint8)
        grain = cv2.resize(grain, (w, h), interpolation=cv2.INTER_LINEAR)
        tex = cv2.addWeighted(tex, 1.0, cv2.merge([grain, grain, grain]), 1.0, -128.0)
        lines = map_lines(geometry)
        mark_px = max(1, int(round(0.15 * to_px)))
        if lines.white:
            cv2.polylines(tex, [px(ln) for ln in lines.white], False, _u8(marking), mark_px, cv2.LINE_AA, shift)
        if lines.yellow:
            yellow = _u8(np.array([235.0, 190.0, 40.0]) * b)
            cv2.polylines(tex, [px(ln) for ln in lines.yellow], False, yellow, max(1, int(round(0.12 * to_px))),
                          cv2.LINE_AA, shift)
        stop_px = max(1, int(round(STOP_LINE_WIDTH * to_px)))
        for seg, _kind, _light in lines.stop:
            cv2.polylines(tex, [px(seg)], False, _u8(marking), stop_px, cv2.LINE_AA, shift)
        self.levels = [tex]
        for _ in range(self.LEVELS - 1):
            if min(self.levels[-1].shape[:2]) < 4:
                break
            self.levels.append(cv2.pyrDown(self.levels[-1]))
        self.res = res
        self.origin = (x0, y0)

    def tex_to_world(self, level: int) -> np.ndarray:
        """3x3: texture pixel of `level` -> world ground point (x, y, 1)."""
        s = self.res * (1 << level)
        return np.array([[s, 0.0, self.origin[0]], [0.0, s, self.origin[1]], [0.0, 0.0, 1.0]])


# ---------------------------------------------------------------- cameras


class _Camera:
    def __init__(self, name: str, cfg: SensorConfig):
        self.name, self.mount = name, CAMERA_MOUNTS[name]
        self.width, self.height = cfg.width, cfg.height
        self.K = intrinsic(cfg.width, cfg.height, self.mount.fov)
        self.cam2ego = cam2ego(self.mount)
        self.tan_x = (cfg.width / 2 + 2) / self.K[0, 0]  # frustum half-widths (+2 px margin)
        self.tan_y = (cfg.height / 2 + 2) / self.K[1, 1]

    def bands(self, texel_m: float) -> list[tuple[int, int, int]]:
        """Ground rows (below the horizon, row cy) as bands (first row, end row, pyramid
        level): each row samples the level whose texel matches its ground footprint (the
        geometric mean of its lateral and longitudinal metres per pixel)."""
        fx, fy, cy = self.K[0, 0], self.K[1, 1], self.K[1, 2]
        out: list[tuple[int, int, int]] = []
        for v in range(int(math.floor(cy)) + 1, self.height):
            d = fy * self.mount.z / (v - cy)  # distance of the row's ground point
            footprint = math.sqrt((d / fx) * (d * d / (fy * self.mount.z)))
            level = int(np.clip(round(math.log2(max(footprint / texel_m, 1.0))), 0, _GroundTexture.LEVELS - 1))
            if out and out[-1][2] == level:
                out[-1] = (out[-1][0], v + 1, level)
            else:
                out.append((v, v + 1, level))
        return out

    def background(self, weather: Weather, ground: np.ndarray) -> np.ndarray:
        """Sky gradient above the horizon, ground colour below: [H, W, 3] RGB."""
        b = weather.brightness
        sky = _rgb(weather.sky) * b
        cy = self.K[1, 2]
        v = np.arange(self.height, dtype=np.float64)[:, None]
        t = v / max(cy, 1.0)  # 0 at the top, 1 at the horizon
        rows = np.where(v < cy, sky * 0.8 * (1 - t) + _mix(sky, (255, 255, 255), 0.35 * b) * t, ground)  # [H, 3]
        rows = np.clip(np.round(rows), 0, 255).astype(np.uint8)
        return np.ascontiguousarray(np.broadcast_to(rows[:, None], (self.height, self.width, 3)))


class SensorSuite:
    """The cameras and BEVs of the embedded world (see the module docstring)."""

    def __init__(self, cfg: SensorConfig | None = None):
        self.cfg = cfg or SensorConfig()
        self.cameras = {name: _Camera(name, self.cfg) for name in self.cfg.cameras}
        self.bev = BevRenderer(self.cfg.bev)
        self.names = tuple(self.cameras) + BEV_SENSORS
        self._texture: _GroundTexture | None = None

    def reset(self, geometry: MapGeometry, weather: Weather) -> None:
        """Precompute what is static on this route: ground texture, backgrounds, BEV map."""
        self.weather = weather
        self._texture = _GroundTexture(geometry, weather, self.cfg)
        self._backgrounds = {n: c.background(weather, self._texture.ground) for n, c in self.cameras.items()}
        self._bands = {n: c.bands(self._texture.res) for n, c in self.cameras.items()}
        self._border = _u8(self._texture.ground)
        self._templates: dict[tuple, _Template] = {}  # actor parts by look (brightness is per route)
        self.bev.reset(geometry)

    def calibration(self) -> dict[str, dict]:
        """Per camera: `intrinsic` 3x3, `cam2ego` 4x4 (numpy), `width`, `height`, `fov`, `mount`."""
        return {n: {"intrinsic": c.K.copy(), "cam2ego": c.cam2ego.copy(), "width": c.width,
                    "height": c.height, "fov": c.mount.fov, "mount": c.mount}
                for n, c in self.cameras.items()}

    def world2cam(self, ego: Actor) -> dict[str, np.ndarray]:
        """Per camera, the 4x4 world -> camera matrix at this ego pose."""
        return {n: world2cam(ego, c.cam2ego) for n, c in self.cameras.items()}

    def render(self, snapshot: Snapshot, which: Iterable[str]) -> dict[str, np.ndarray]:
        """The requested sensors' images at this step (names in `self.names`)."""
        if self._texture is None:
            raise RuntimeError("SensorSuite.render before reset(geometry, weather)")
        which = list(which)
        bad = [n for n in which if n not in self.names]
        if bad:
            raise ValueError(f"unknown sensors {bad} (this suite has {list(self.names)})")
        out: dict[str, np.ndarray] = {}
        cams = [n for n in which if n in self.cameras]
        if cams:
            boxes = _build_boxes(snapshot, self.weather.brightness, self.cfg.siren_period_s, self._templates)
            for n in cams:
                out[n] = self._render_camera(self.cameras[n], snapshot.ego, boxes)
        if any(n in BEV_SENSORS for n in which):
            rgb, sem = self.bev.render(snapshot)
            if "rgb_top_down" in which:
                out["rgb_top_down"] = rgb
            if "bev_semantic" in which:
                out["bev_semantic"] = sem
        return {n: out[n] for n in which}

    # -- one camera

    SHIFT = 3

    def _render_camera(self, cam: _Camera, ego: Actor, boxes: _Boxes) -> np.ndarray:
        tex = self._texture
        img = self._backgrounds[cam.name].copy()
        w2c = world2cam(ego, cam.cam2ego)
        w2o = CAM_TO_OPTICAL @ w2c[:3]  # [3, 4] world -> optical frame
        # Ground: homography of the z = 0 plane, K [r1 r2 t].
        h_world = cam.K @ w2o[:, [0, 1, 3]]
        for r0, r1, level in self._bands[cam.name]:
            m = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -r0], [0.0, 0.0, 1.0]]) @ h_world @ tex.tex_to_world(level)
            cv2.warpPerspective(tex.levels[min(level, len(tex.levels) - 1)], m, (cam.width, r1 - r0),
                                dst=img[r0:r1], flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                borderValue=self._border)
        if len(boxes.corners):
            self._draw_boxes(img, cam, w2c, w2o, boxes)
        return img

    def _draw_boxes(self, img: np.ndarray, cam: _Camera, w2c: np.ndarray, w2o: np.ndarray,
                    boxes: _Boxes) -> None:
        near, far = self.cfg.near_m, self.cfg.far_m
        rot, t = w2o[:, :3], w2o[:, 3]
        # Distance from the camera to each actor's hull (closest point): the draw order.
        d = invert_rigid(w2c)[:3, 3] - boxes.actor_pos  # [A, 3]
        c, s = np.cos(boxes.actor_yaw), np.sin(boxes.actor_yaw)
        cam_local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], 1)  # [A, 3]
        local = cam_local - boxes.hull_centre
        hull_dist = np.linalg.norm(local - np.clip(local, -boxes.hull_half, boxes.hull_half), axis=1)
        # Within an actor, a part is drawn after every part it may occlude: count, per part,
        # the parts that go before it (the pair order is a total order, so this ranks them).
        cb = cam_local[boxes.actor]  # [B, 3] camera in each box's actor frame
        box_dist = np.linalg.norm(cb - np.clip(cb, boxes.lo, boxes.hi), axis=1)
        pi, pj, pax = boxes.pair_i, boxes.pair_j, boxes.pair_axis
        upper_nearer = cb[pi, np.maximum(pax, 0)] > boxes.pair_plane  # camera on the high side
        i_first = np.where(pax >= 0, upper_nearer == boxes.pair_i_lower, box_dist[pi] > box_dist[pj])
        rank = np.bincount(np.where(i_first, pj, pi), minlength=len(boxes.actor))  # [B]
        pts = boxes.corners @ rot.T + t  # [B, 8, 3] optical frame
        fv = pts[:, _FACES]  # [B, 6, 4, 3]
        nrm = boxes.normals @ rot.T  # [B, 6, 3]
        centre = fv.mean(axis=2)  # [B, 6, 3]
        z = fv[..., 2]  # [B, 6, 4]
        front = np.einsum("bfk,bfk->bf", centre, nrm) < 0  # faces turned to the camera
        in_front = z >= near
        all_front, any_front = in_front.all(-1), in_front.any(-1)
        x, y = fv[..., 0], fv[..., 1]
        outside = ((x > z * cam.tan_x).all(-1) | (x < -z * cam.tan_x).all(-1)
                   | (y > z * cam.tan_y).all(-1) | (y < -z * cam.tan_y).all(-1))
        visible = front & any_front & ~(all_front & outside) & (hull_dist < far)[boxes.actor][:, None]
        bi, fi = np.nonzero(visible)
        if not len(bi):
            return
        face_dist = np.linalg.norm(centre[bi, fi], axis=1)
        order = np.lexsort((-face_dist, rank[bi], -hull_dist[boxes.actor[bi]]))  # far actors first
        bi, fi = bi[order], fi[order]
        K, fix = cam.K, float(1 << self.SHIFT)
        f_xy, c_xy = np.array([K[0, 0], K[1, 1]]), np.array([K[0, 2], K[1, 2]])
        lim = 1 << 26  # keep fixed-point coordinates far from int32 overflow

        def to_px(poly: np.ndarray) -> np.ndarray:  # [..., n, 3] optical -> fixed-point pixels
            uv = poly[..., :2] / poly[..., 2:3] * f_xy + c_xy
            return np.clip(np.round(uv * fix), -lim, lim).astype(np.int32)

        sel = fv[bi, fi]  # [F, 4, 3]
        unclipped = all_front[bi, fi]
        px = np.zeros(sel.shape[:2] + (2,), np.int32)
        px[unclipped] = to_px(sel[unclipped])
        line = cv2.LINE_AA if self.cfg.antialias else cv2.LINE_8
        for k in range(len(bi)):
            if unclipped[k]:
                p = px[k]
            else:
                poly = _clip_near(sel[k], near)  # partly behind the camera: cut, never smeared
                if len(poly) < 3:
                    continue
                p = to_px(poly)
            cv2.fillConvexPoly(img, p, boxes.colors[bi[k]][fi[k]], line, self.SHIFT)
