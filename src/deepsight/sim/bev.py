"""Ego-centred bird's-eye views: `rgb_top_down` (a top-down render) and `bev_semantic`
(uint8 class ids), and the static map geometry (lane edges, markings) the cameras share.

Conventions (docs/data_format.md, "BEV conventions"): ego heading up, ego x (forward) to
the top of the image, ego y (right) to the right; `size` x `size` pixels at
`meters_per_pixel`, the ego position at pixel (row size//2, col size//2).

What is static per route (road, shoulders, sidewalks, the route band) is rasterised once
at `reset` in world coordinates and warped into the ego frame with one `cv2.warpAffine`
per output and step. Thin lines (lane markings, stop lines) are drawn per step from
world polylines, because warping a 1-pixel line with nearest sampling breaks it up.

`bev_semantic` draws classes in this priority order (later wins where they overlap):
unlabeled 0 < sidewalk/shoulder 13 < road 1 < ego route 3 < lane marking 2 < stop line /
stop sign 12 and traffic-light state 9/10/11 (drawn on the stop line the light governs,
and on the light's own footprint) < static obstacle 8 < walker 6 < vehicle 5 <
emergency vehicle 7 < ego 4.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from deepsight.conventions import (  # the class table of docs/data_format.md
    BEV_COLORS,
    EGO_CLASS,
    EMERGENCY_CLASS,
    LIGHT_GREEN,
    LIGHT_RED,
    LIGHT_YELLOW,
    MARKING,
    OBSTACLE,
    ROAD,
    ROUTE,
    SIDEWALK,
    STOP,
    UNLABELED,
    VEHICLE,
    WALKER_CLASS,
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
    Lane,
    MapGeometry,
    Snapshot,
)

YELLOW_LINE = (235, 200, 40)  # double (centre) lines in rgb_top_down; class 2 like any marking
ACTOR_CLASS: dict[str, int] = {
    EGO: EGO_CLASS, CAR: VEHICLE, TRUCK: VEHICLE, EMERGENCY: EMERGENCY_CLASS, WALKER: WALKER_CLASS,
    CONE: OBSTACLE, BARRIER: OBSTACLE, STOP_SIGN: STOP,
}  # traffic lights take the class of their state (LIGHT_CLASS)
LIGHT_CLASS = {"red": LIGHT_RED, "yellow": LIGHT_YELLOW, "green": LIGHT_GREEN}
# Draw order of actor classes (priority, low to high); lights and signs go with the stop lines.
_ACTOR_ORDER = (LIGHT_RED, LIGHT_YELLOW, LIGHT_GREEN, STOP, OBSTACLE, WALKER_CLASS, VEHICLE,
                EMERGENCY_CLASS, EGO_CLASS)

# Lane-marking geometry (metres): dashes 3 m on / 5 m off; a double line is two lines
# `DOUBLE_GAP` either side of the lane boundary.
DASH_ON, DASH_OFF = 3.0, 5.0
MARKING_WIDTH, DOUBLE_GAP, STOP_LINE_WIDTH = 0.15, 0.15, 0.4
MARKINGS = ("solid", "dashed", "double", "none")
LANE_KINDS = ("driving", "shoulder", "sidewalk")


class MapError(ValueError):
    """A MapGeometry that cannot be drawn; the message names the lane or stop line."""


# ---------------------------------------------------------------- static map geometry


def _check_lane(lane: Lane) -> np.ndarray:
    c = np.asarray(lane.centre, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 2 or len(c) < 2:
        raise MapError(f"lane {lane.id!r}: centre must be an [N>=2, 2] polyline, got shape {c.shape}")
    if not np.isfinite(c).all():
        raise MapError(f"lane {lane.id!r}: centre has non-finite points")
    if not lane.width > 0:
        raise MapError(f"lane {lane.id!r}: width must be positive, got {lane.width}")
    for side in ("left_marking", "right_marking"):
        if getattr(lane, side) not in MARKINGS:
            raise MapError(f"lane {lane.id!r}: {side} {getattr(lane, side)!r} is not one of {MARKINGS}")
    if lane.kind not in LANE_KINDS:
        raise MapError(f"lane {lane.id!r}: kind {lane.kind!r} is not one of {LANE_KINDS}")
    keep = np.r_[True, np.linalg.norm(np.diff(c, axis=0), axis=1) > 1e-6]  # drop repeated points
    if keep.sum() < 2:
        raise MapError(f"lane {lane.id!r}: centre has fewer than two distinct points")
    return c[keep]


def offset_polyline(points: np.ndarray, offset: float) -> np.ndarray:
    """The polyline [N, 2] shifted `offset` metres to its right (negative: left).

    World y points right of x, so the right normal of heading (dx, dy) is (-dy, dx).
    Vertex normals average the adjacent segments' so consecutive quads share edges.
    """
    d = np.diff(points, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    seg_n = np.stack([-d[:, 1], d[:, 0]], axis=1)  # [N-1, 2]
    n = np.concatenate([seg_n[:1], seg_n[:-1] + seg_n[1:], seg_n[-1:]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
    # Keep the offset distance right at joints (miter), capped where a joint is sharp.
    cos_half = np.concatenate([[1.0], np.einsum("ij,ij->i", n[1:-1], seg_n[1:]), [1.0]])
    return points + n * (offset / np.clip(cos_half, 0.5, 1.0))[:, None]


def lane_quads(lane: Lane) -> np.ndarray:
    """Road-surface quads of a lane, [N-1, 4, 2] world metres (left0, left1, right1, right0)."""
    c = _check_lane(lane)
    left, right = offset_polyline(c, -lane.width / 2), offset_polyline(c, lane.width / 2)
    return np.stack([left[:-1], left[1:], right[1:], right[:-1]], axis=1)


def dash_pieces(points: np.ndarray, on: float = DASH_ON, off: float = DASH_OFF) -> list[np.ndarray]:
    """The dashes of a dashed line along `points` [N, 2], as polylines (arclength from 0)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    pieces = []
    for a in np.arange(0.0, s[-1], on + off):
        b = min(a + on, s[-1])
        inner = (s > a) & (s < b)
        ends = [np.array([np.interp(v, s, points[:, 0]), np.interp(v, s, points[:, 1])]) for v in (a, b)]
        pieces.append(np.vstack([ends[0], points[inner], ends[1]]))
    return pieces


@dataclass
class MapLines:
    """World-frame line geometry of the static map (metres), shared by BEV and cameras."""

    white: list[np.ndarray]  # solid lines and dashes, [n, 2] each
    yellow: list[np.ndarray]  # both lines of each double marking
    stop: list[tuple[np.ndarray, str, int | None]]  # ([2, 2] segment, kind, light id)


def map_lines(geometry: MapGeometry) -> MapLines:
    """Lane markings and stop lines of a map. A boundary two lanes share may be listed by
    both; drawing it twice is harmless."""
    white: list[np.ndarray] = []
    yellow: list[np.ndarray] = []
    for lane in geometry.lanes:
        c = _check_lane(lane)
        for side, sign in (("left_marking", -1.0), ("right_marking", 1.0)):
            style = getattr(lane, side)
            edge = offset_polyline(c, sign * lane.width / 2)
            if style == "solid":
                white.append(edge)
            elif style == "dashed":
                white += dash_pieces(edge)
            elif style == "double":
                yellow += [offset_polyline(c, sign * lane.width / 2 + g) for g in (-DOUBLE_GAP, DOUBLE_GAP)]
    stop = []
    for i, sl in enumerate(geometry.stop_lines):
        seg = np.array([sl.a, sl.b], dtype=np.float64)
        if seg.shape != (2, 2) or not np.isfinite(seg).all():
            raise MapError(f"stop line {i}: a and b must be finite (x, y) points, got {sl.a}, {sl.b}")
        if sl.kind not in ("light", "stop"):
            raise MapError(f"stop line {i}: kind {sl.kind!r} is not 'light' or 'stop'")
        stop.append((seg, sl.kind, sl.light_id))
    return MapLines(white, yellow, stop)


def map_bounds(geometry: MapGeometry, margin: float) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) around every lane edge and the route, plus `margin` metres."""
    if not geometry.lanes:
        raise MapError("map geometry has no lanes")
    pts = [q.reshape(-1, 2) for q in (lane_quads(lane) for lane in geometry.lanes)]
    route = np.asarray(geometry.route, dtype=np.float64).reshape(-1, 2)
    allp = np.concatenate(pts + [route])
    (x0, y0), (x1, y1) = allp.min(0) - margin, allp.max(0) + margin
    return float(x0), float(y0), float(x1), float(y1)


def light_state(snapshot: Snapshot, light_id: int | None) -> str:
    """The state of a light: `snapshot.lights` first, else the traffic-light actor's state."""
    if light_id is None:
        return ""
    if light_id in snapshot.lights:
        return snapshot.lights[light_id]
    for a in snapshot.actors:
        if a.kind == TRAFFIC_LIGHT and a.id == light_id:
            return a.state
    return ""


def actor_class(actor: Actor, snapshot: Snapshot) -> int:
    """The BEV class of an actor; a light's class is its state (stop class when unknown)."""
    if actor.kind == TRAFFIC_LIGHT:
        return LIGHT_CLASS.get(light_state(snapshot, actor.id), STOP)
    try:
        return ACTOR_CLASS[actor.kind]
    except KeyError:
        raise MapError(f"actor {actor.id}: unknown kind {actor.kind!r} (known: {sorted(ACTOR_CLASS)} "
                       f"and {TRAFFIC_LIGHT!r})") from None


# ---------------------------------------------------------------- the BEV renderer


@dataclass
class BevConfig:
    size: int = 128  # pixels per side
    meters_per_pixel: float = 0.5
    route_width_m: float = 2.0  # width of the ego-route band
    route_tint: bool = True  # show the route band in rgb_top_down (always in bev_semantic)
    margin_m: float = 50.0  # map raster beyond the outermost lane (BEV half-diagonal is 45 m)

    def __post_init__(self) -> None:
        if self.size < 8 or self.meters_per_pixel <= 0 or self.route_width_m < 0:
            raise ValueError(f"bev: bad size/meters_per_pixel/route_width_m in {self}")

    @property
    def ego_pixel(self) -> tuple[int, int]:
        """(row, col) of the ego position."""
        return self.size // 2, self.size // 2


def world_to_bev(points: np.ndarray, ego: Actor, cfg: BevConfig) -> np.ndarray:
    """World points [..., 2] to BEV pixel coordinates [..., 2] as (col, row), float."""
    m = _world_to_bev_affine(ego, cfg)
    p = np.asarray(points, dtype=np.float64)
    return p @ m[:, :2].T + m[:, 2]


def _world_to_bev_affine(ego: Actor, cfg: BevConfig) -> np.ndarray:
    """2x3 affine world (x, y) -> BEV (col, row)."""
    c, s = np.cos(ego.yaw), np.sin(ego.yaw)
    r = 1.0 / cfg.meters_per_pixel
    row0, col0 = cfg.ego_pixel
    # ego x_e = c dx + s dy (up, so row decreases), y_e = -s dx + c dy (right, col increases)
    lin = np.array([[-s * r, c * r], [-c * r, -s * r]])
    off = np.array([col0, row0]) - lin @ np.array([ego.x, ego.y])
    return np.hstack([lin, off[:, None]])


class BevRenderer:
    """Both BEV outputs of one route; `reset` once per route, `render` per step."""

    SHIFT = 3  # sub-pixel bits for OpenCV drawing

    def __init__(self, cfg: BevConfig | None = None):
        self.cfg = cfg or BevConfig()
        self._lines: MapLines | None = None

    def reset(self, geometry: MapGeometry) -> None:
        cfg = self.cfg
        x0, y0, x1, y1 = map_bounds(geometry, cfg.margin_m)
        res = cfg.meters_per_pixel
        w, h = int(np.ceil((x1 - x0) / res)) + 1, int(np.ceil((y1 - y0) / res)) + 1
        if w * h > 40_000_000:
            raise MapError(f"map is {x1 - x0:.0f} x {y1 - y0:.0f} m: too large for a {res} m/px BEV raster")
        self._origin = (x0, y0)
        # Map raster: col <-> world x, row <-> world y, pixel (0, 0) centred on (x0, y0).
        self._map_to_world = np.array([[res, 0.0, x0], [0.0, res, y0], [0.0, 0.0, 1.0]])
        sem = np.zeros((h, w), np.uint8)
        rgb = np.empty((h, w, 3), np.uint8)
        rgb[:] = BEV_COLORS[UNLABELED]
        to_px = np.array([[1 / res, 0.0], [0.0, 1 / res]]), -np.array([x0, y0]) / res
        kinds = [(SIDEWALK, ("shoulder", "sidewalk")), (ROAD, ("driving",))]
        for cls, lane_kinds in kinds:
            for lane in geometry.lanes:
                if lane.kind not in lane_kinds:
                    continue
                for p in self._fixed(lane_quads(lane) @ to_px[0].T + to_px[1]):
                    cv2.fillConvexPoly(sem, p, cls, cv2.LINE_8, self.SHIFT)
                    cv2.fillConvexPoly(rgb, p, BEV_COLORS[cls], cv2.LINE_AA, self.SHIFT)
        route = np.asarray(geometry.route, dtype=np.float64).reshape(-1, 2)
        if len(route) >= 2 and cfg.route_width_m > 0:
            p = self._fixed(route @ to_px[0].T + to_px[1])
            thick = max(1, int(round(cfg.route_width_m / res)))
            cv2.polylines(sem, [p], False, ROUTE, thick, cv2.LINE_8, self.SHIFT)
            if cfg.route_tint:
                cv2.polylines(rgb, [p], False, BEV_COLORS[ROUTE], thick, cv2.LINE_AA, self.SHIFT)
        self._map_sem, self._map_rgb = sem, rgb
        self._lines = map_lines(geometry)
        # Per-line bounding boxes so each step transforms only the lines near the ego.
        self._line_sets = []
        for lines, color in ((self._lines.white, BEV_COLORS[MARKING]), (self._lines.yellow, YELLOW_LINE)):
            if lines:
                boxes = np.array([[ln[:, 0].min(), ln[:, 1].min(), ln[:, 0].max(), ln[:, 1].max()] for ln in lines])
                self._line_sets.append((lines, boxes, color))

    @classmethod
    def _fixed(cls, px: np.ndarray) -> np.ndarray:
        """Float pixel coordinates to OpenCV's fixed-point int32 (SHIFT fractional bits)."""
        return np.round(px * (1 << cls.SHIFT)).astype(np.int32)

    def render(self, snapshot: Snapshot) -> tuple[np.ndarray, np.ndarray]:
        """(rgb_top_down uint8 [S, S, 3] RGB, bev_semantic uint8 [S, S] class ids)."""
        if self._lines is None:
            raise RuntimeError("BevRenderer.render before reset(geometry)")
        cfg, ego = self.cfg, snapshot.ego
        S = cfg.size
        a = _world_to_bev_affine(ego, cfg)
        m = a @ self._map_to_world  # map raster pixel -> BEV pixel
        sem = cv2.warpAffine(self._map_sem, m, (S, S), flags=cv2.INTER_NEAREST,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=UNLABELED)
        rgb = cv2.warpAffine(self._map_rgb, m, (S, S), flags=cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=BEV_COLORS[UNLABELED])
        reach = S * cfg.meters_per_pixel * 0.75  # > half-diagonal of the view
        lo, hi = np.array([ego.x - reach, ego.y - reach]), np.array([ego.x + reach, ego.y + reach])
        lin, off = a[:, :2].T, a[:, 2]
        for lines, boxes, color in self._line_sets:
            near = np.nonzero((boxes[:, 0] < hi[0]) & (boxes[:, 2] > lo[0])
                              & (boxes[:, 1] < hi[1]) & (boxes[:, 3] > lo[1]))[0]
            if len(near):
                pts = [self._fixed(lines[i] @ lin + off) for i in near]
                cv2.polylines(sem, pts, False, MARKING, 1, cv2.LINE_8, self.SHIFT)
                cv2.polylines(rgb, pts, False, color, 1, cv2.LINE_AA, self.SHIFT)
        stop_thick = max(1, int(round(STOP_LINE_WIDTH / cfg.meters_per_pixel)))
        for seg, kind, light_id in self._lines.stop:
            cls = LIGHT_CLASS.get(light_state(snapshot, light_id), STOP) if kind == "light" else STOP
            p = self._fixed(seg @ lin + off)
            cv2.polylines(sem, [p], False, cls, stop_thick, cv2.LINE_8, self.SHIFT)
            cv2.polylines(rgb, [p], False, BEV_COLORS[cls], stop_thick, cv2.LINE_AA, self.SHIFT)
        self._draw_actors(snapshot, sem, rgb, lin, off, lo - 10, hi + 10)
        return rgb, sem

    def _draw_actors(self, snapshot: Snapshot, sem: np.ndarray, rgb: np.ndarray, lin: np.ndarray,
                     off: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        res = self.cfg.meters_per_pixel
        items = []
        for actor in [*snapshot.actors, snapshot.ego]:
            cls = actor_class(actor, snapshot)
            if not (lo[0] < actor.x < hi[0] and lo[1] < actor.y < hi[1]):
                continue
            items.append((_ACTOR_ORDER.index(cls), cls, actor))
        items.sort(key=lambda it: it[0])  # stable: same-class actors keep the snapshot order
        for _, cls, actor in items:
            # Lights and signs are thin poles: give them a footprint of at least 1 m so they show.
            floor = 1.0 if actor.kind in (TRAFFIC_LIGHT, STOP_SIGN) else res
            box = Actor(actor.id, actor.kind, actor.x, actor.y, actor.yaw,
                        max(actor.length, floor), max(actor.width, floor), actor.height)
            corners = box.corners() @ lin + off  # [4, 2] (col, row)
            p = self._fixed(corners)
            cv2.fillConvexPoly(sem, p, cls, cv2.LINE_8, self.SHIFT)
            cv2.fillConvexPoly(rgb, p, BEV_COLORS[cls], cv2.LINE_AA, self.SHIFT)
            if cls in (VEHICLE, EMERGENCY_CLASS, EGO_CLASS):
                # Heading mark: a lighter front third (front-left, front-right come first).
                front = corners[:2]
                mid = corners[:2] + (corners[[3, 2]] - corners[:2]) / 3.0
                light = tuple(min(255, int(v * 0.5 + 128)) for v in BEV_COLORS[cls])
                cv2.fillConvexPoly(rgb, self._fixed(np.vstack([front, mid[::-1]])), light,
                                   cv2.LINE_AA, self.SHIFT)
