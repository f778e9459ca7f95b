"""Road layouts on highway-env lanes, and fast vectorised lane queries.

`RoadBuilder` turns a few calls (`road` for straight or curved two-way roads, `junction`
for a cross or T junction with turning arcs) into a highway-env `RoadNetwork` of
`StraightLane`/`CircularLane`s plus what the network has no place for: shoulders and
sidewalks (geometry-only strips), junction boxes, stop lines and per-lane metadata
(kind, markings). `LaneMap` answers "which lanes contain this point" in a few microseconds
with a uniform grid over 1 m lane segments; the world uses it for its infraction tests and
for the vehicles' lane look-up (highway-env's own look-up scans every lane of the network).

Frame: highway-env's (x along the map, y to the right of x); positive lateral offsets are
to the right of a lane's driving direction. Lane ids inside one highway-env edge count
from the centre line outwards (0 = next to the centre line).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from highway_env.road.lane import AbstractLane, CircularLane, LineType, StraightLane
from highway_env.road.road import LaneIndex, RoadNetwork

LANE_WIDTH = 3.5  # m, a CARLA town lane
SHOULDER = 1.5  # m of paved shoulder outside the outermost lane
SIDEWALK = 2.5  # m of sidewalk outside the shoulder
SAMPLE_STEP = 1.0  # m between lane samples (curved lanes; straight lanes are one segment)
END_TOL = 0.2  # m a point may lie beyond a lane's end and still be on it


@dataclass
class LaneMeta:
    """What the renderers and the infraction tests need beyond highway-env's lane."""

    kind: str = "driving"  # driving | shoulder | sidewalk
    junction: bool = False
    left_marking: str = "dashed"  # solid | dashed | double | none
    right_marking: str = "dashed"
    speed_limit: float = 13.9


@dataclass
class Straight:
    """A straight centre line from p0 to p1 (the forward driving direction)."""

    p0: tuple[float, float]
    p1: tuple[float, float]

    def lane(self, lateral: float, reverse: bool, width: float, speed_limit: float) -> AbstractLane:
        p0, p1 = np.asarray(self.p0, float), np.asarray(self.p1, float)
        d = (p1 - p0) / np.linalg.norm(p1 - p0)
        n = np.array([-d[1], d[0]])  # right of the forward direction
        a, b = p0 + lateral * n, p1 + lateral * n
        if reverse:
            a, b = b, a
        return StraightLane(a, b, width=width, line_types=(LineType.NONE, LineType.NONE),
                            speed_limit=speed_limit)

    def point(self, t: float, lateral: float = 0.0) -> np.ndarray:
        """Point at arc length t from p0, offset to the right by `lateral`."""
        p0, p1 = np.asarray(self.p0, float), np.asarray(self.p1, float)
        d = (p1 - p0) / np.linalg.norm(p1 - p0)
        return p0 + t * d + lateral * np.array([-d[1], d[0]])

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.subtract(self.p1, self.p0)))


@dataclass
class Arc:
    """A circular centre line; `clockwise` (phase increasing) is a right-hand curve here."""

    center: tuple[float, float]
    radius: float
    phase0: float
    phase1: float
    clockwise: bool

    def lane(self, lateral: float, reverse: bool, width: float, speed_limit: float) -> AbstractLane:
        direction = 1 if self.clockwise else -1
        r = self.radius - lateral * direction  # the right side of a clockwise arc is inside
        if reverse:
            return CircularLane(self.center, r, self.phase1, self.phase0, not self.clockwise,
                                width=width, line_types=(LineType.NONE, LineType.NONE),
                                speed_limit=speed_limit)
        return CircularLane(self.center, r, self.phase0, self.phase1, self.clockwise, width=width,
                            line_types=(LineType.NONE, LineType.NONE), speed_limit=speed_limit)

    def point(self, t: float, lateral: float = 0.0) -> np.ndarray:
        return self.lane(lateral, False, 1.0, 1.0).position(t, 0.0)

    @property
    def length(self) -> float:
        return abs(self.phase1 - self.phase0) * self.radius


def sample_lane(lane: AbstractLane, step: float = SAMPLE_STEP) -> np.ndarray:
    """Centre points [N, 2] along the lane's driving direction (straight lanes: 2 points)."""
    n = 2 if type(lane) is StraightLane else max(2, math.ceil(lane.length / step) + 1)
    s = np.linspace(0.0, lane.length, n)
    return np.array([lane.position(float(x), 0.0) for x in s])


@dataclass
class StopLineSpec:
    """A stop line across the incoming lanes of a junction arm (world metres)."""

    a: np.ndarray
    b: np.ndarray
    lanes: list[LaneIndex]  # the network lanes it governs (their ends)
    arm: int
    pole: np.ndarray  # where a light or sign stands (on the sidewalk, right of the lanes)
    heading: float  # the governed lanes' driving direction


@dataclass
class JunctionSpec:
    """A built junction: its centre, box polygon, arms and stop lines."""

    center: np.ndarray
    half: float
    box: np.ndarray  # [4, 2]
    arms: list[float]  # outward directions (rad)
    stop_lines: dict[int, StopLineSpec] = field(default_factory=dict)

    def node_in(self, arm: int) -> tuple[str, str]:
        return (f"a{arm}", f"j{arm}")

    def node_out(self, arm: int) -> tuple[str, str]:
        return (f"x{arm}", f"b{arm}")


class RoadBuilder:
    """Collects one route's road layout: network lanes, strips, junction boxes, metadata."""

    def __init__(self, width: float = LANE_WIDTH, speed_limit: float = 13.9):
        self.width = width
        self.speed_limit = speed_limit
        self.net = RoadNetwork()
        self.meta: dict[LaneIndex, LaneMeta] = {}
        self.strips: list[tuple[AbstractLane, LaneMeta]] = []  # not in the network
        self.junctions: list[JunctionSpec] = []

    def add_lane(self, a: str, b: str, lane: AbstractLane, meta: LaneMeta) -> LaneIndex:
        self.net.add_lane(a, b, lane)
        index = (a, b, len(self.net.graph[a][b]) - 1)
        self.meta[index] = meta
        return index

    def road(
        self,
        centre: Straight | Arc,
        fwd: tuple[str, str] | None,
        bwd: tuple[str, str] | None = None,
        n_fwd: int = 1,
        n_bwd: int = 0,
        speed_limit: float | None = None,
        shoulder: float = SHOULDER,
        sidewalk: float = SIDEWALK,
        shoulder_left: float | None = None,
    ) -> None:
        """A road along `centre`: `n_fwd` lanes right of it (edge `fwd`), `n_bwd` left of it
        driving the other way (edge `bwd`), then a shoulder and a sidewalk on each side."""
        w, v = self.width, speed_limit or self.speed_limit
        two_way = n_fwd > 0 and n_bwd > 0
        for k in range(n_fwd):
            left = ("double" if two_way else "solid") if k == 0 else "dashed"
            right = "solid" if k == n_fwd - 1 else "dashed"
            self.add_lane(*fwd, centre.lane((k + 0.5) * w, False, w, v), LaneMeta("driving", False, left, right, v))
        for k in range(n_bwd):
            left = ("double" if two_way else "solid") if k == 0 else "dashed"
            right = "solid" if k == n_bwd - 1 else "dashed"
            self.add_lane(*bwd, centre.lane(-(k + 0.5) * w, True, w, v), LaneMeta("driving", False, left, right, v))
        # strips (forward-frame lateral offsets): right side beyond the forward lanes,
        # left side beyond the backward lanes (or beyond the centre for one-way roads)
        right0 = n_fwd * w
        left0 = -n_bwd * w
        sh_l = shoulder if shoulder_left is None else shoulder_left
        for lat0, sign, sh in ((right0, 1.0, shoulder), (left0, -1.0, sh_l)):
            if sh > 0:
                lane = centre.lane(lat0 + sign * sh / 2, False, sh, v)
                self.strips.append((lane, LaneMeta("shoulder", False, "none", "none", v)))
            if sidewalk > 0:
                lane = centre.lane(lat0 + sign * (sh + sidewalk / 2), False, sidewalk, v)
                self.strips.append((lane, LaneMeta("sidewalk", False, "none", "none", v)))

    def connector(self, a: str, b: str, lane: AbstractLane, speed_limit: float | None = None) -> LaneIndex:
        """A lane inside a junction (no markings)."""
        lane.speed_limit = speed_limit or self.speed_limit
        return self.add_lane(a, b, lane, LaneMeta("driving", True, "none", "none", lane.speed_limit))

    def junction(
        self,
        center: tuple[float, float],
        arms: list[float],
        arm_length: float | list[float] = 80.0,
        half: float = 10.0,
        speed_limit: float | None = None,
        turn_speed: float = 8.0,
    ) -> JunctionSpec:
        """A junction at `center` with one two-way, one-lane-each-way arm per outward
        direction in `arms` (radians, multiples of pi/2), connected by straight lanes and
        turning arcs. Arm k's incoming edge is (a{k}, j{k}) and outgoing (x{k}, b{k});
        connectors are (j{k}, x{m}). Stop lines sit across each incoming lane at the box."""
        c = np.asarray(center, float)
        w = self.width
        lengths = arm_length if isinstance(arm_length, list) else [arm_length] * len(arms)
        spec = JunctionSpec(c, half, np.zeros((4, 2)), list(arms))
        for k, (th, length) in enumerate(zip(arms, lengths, strict=True)):
            u = np.array([math.cos(th), math.sin(th)])
            # the arm's centre line runs toward the junction (the incoming direction)
            outer, entry = c + u * (half + length), c + u * half
            self.road(Straight(tuple(outer), tuple(entry)), fwd=spec.node_in(k), bwd=spec.node_out(k),
                      n_fwd=1, n_bwd=1, speed_limit=speed_limit)
            h_in = -u
            right_in = np.array([-h_in[1], h_in[0]])
            a = c + u * (half + 0.5)
            spec.stop_lines[k] = StopLineSpec(
                a=a, b=a + right_in * w, lanes=[(f"a{k}", f"j{k}", 0)], arm=k,
                pole=c + u * (half + 1.0) + right_in * (w + SHOULDER + 0.8),
                heading=math.atan2(h_in[1], h_in[0]))
        for i, thi in enumerate(arms):
            ui = np.array([math.cos(thi), math.sin(thi)])
            hi = -ui
            ri = np.array([-hi[1], hi[0]])
            e = c + ui * half + ri * (w / 2)  # end of the incoming lane
            for j, thj in enumerate(arms):
                if i == j:
                    continue
                uj = np.array([math.cos(thj), math.sin(thj)])
                nj = np.array([-uj[1], uj[0]])
                x = c + uj * half + nj * (w / 2)  # start of the outgoing lane
                cross = hi[0] * uj[1] - hi[1] * uj[0]
                if abs(cross) < 1e-6:
                    lane = StraightLane(e, x, width=w, line_types=(LineType.NONE, LineType.NONE))
                    self.connector(f"j{i}", f"x{j}", lane, speed_limit)
                    continue
                # turning arc tangent to both lanes: its centre is on the incoming lane's
                # normal, on the side of the turn
                side = ri if cross > 0 else -ri
                radius = abs(np.dot(x - e, hi))
                ctr = e + side * radius
                p0 = math.atan2(e[1] - ctr[1], e[0] - ctr[0])
                p1 = math.atan2(x[1] - ctr[1], x[0] - ctr[0])
                clockwise = cross > 0
                if clockwise and p1 < p0:
                    p1 += 2 * math.pi
                if not clockwise and p1 > p0:
                    p1 -= 2 * math.pi
                lane = CircularLane(ctr, radius, p0, p1, clockwise, width=w,
                                    line_types=(LineType.NONE, LineType.NONE))
                self.connector(f"j{i}", f"x{j}", lane, turn_speed)
        th0 = arms[0]
        u0, n0 = np.array([math.cos(th0), math.sin(th0)]), np.array([-math.sin(th0), math.cos(th0)])
        spec.box = np.array([c + half * (s0 * u0 + s1 * n0) for s0, s1 in ((1, 1), (-1, 1), (-1, -1), (1, -1))])
        self.junctions.append(spec)
        return spec


def lane_id(index: LaneIndex) -> str:
    """The string id of a network lane in MapGeometry."""
    return f"{index[0]}>{index[1]}:{index[2]}"


class LaneMap:
    """Point-in-lane queries over lane centre polylines, vectorised with a uniform grid.

    Every lane is cut into ~1 m segments; a grid cell lists the segments whose band
    (half width + margin) can reach it. A query tests only those segments.
    """

    def __init__(self, items: list[tuple[object, np.ndarray, float, object]], boxes: list[np.ndarray] | None = None,
                 cell: float = 4.0, margin: float = 1.5):
        """`items`: (key, centre [N, 2] in driving direction, width, meta) per lane."""
        self.keys = [k for k, _, _, _ in items]
        self.metas = [m for _, _, _, m in items]
        self.boxes = [np.asarray(b, float) for b in boxes or []]
        self.cell = cell
        a, b, lane_no, s0, width, first, last = [], [], [], [], [], [], []
        for i, (_, pts, w, _) in enumerate(items):
            pts = np.asarray(pts, float)
            seg = np.diff(pts, axis=0)
            cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(seg, axis=1))])
            n = len(seg)
            a.append(pts[:-1])
            b.append(pts[1:])
            lane_no.append(np.full(n, i))
            s0.append(cum[:-1])
            width.append(np.full(n, float(w)))
            first.append(np.arange(n) == 0)
            last.append(np.arange(n) == n - 1)
        self.a = np.concatenate(a)  # [S, 2]
        self.d = np.concatenate(b) - self.a  # [S, 2]
        self.len2 = np.maximum((self.d ** 2).sum(1), 1e-12)
        self.seg_len = np.sqrt(self.len2)
        self.lane_no = np.concatenate(lane_no)
        self.s0 = np.concatenate(s0)
        self.half = np.concatenate(width) / 2
        self.first = np.concatenate(first)
        self.last = np.concatenate(last)
        self.heading = np.arctan2(self.d[:, 1], self.d[:, 0])
        cells: dict[tuple[int, int], list[int]] = {}
        for k in range(len(self.a)):
            p, q = self.a[k], self.a[k] + self.d[k]
            r = self.half[k] + margin
            lo = np.floor((np.minimum(p, q) - r) / cell).astype(int)
            hi = np.floor((np.maximum(p, q) + r) / cell).astype(int)
            for ix in range(lo[0], hi[0] + 1):
                for iy in range(lo[1], hi[1] + 1):
                    cells.setdefault((ix, iy), []).append(k)
        self.grid = {key: np.array(v) for key, v in cells.items()}
        self._empty = np.zeros(0, dtype=int)

    @classmethod
    def from_lanes(cls, lanes: list[tuple[object, AbstractLane, object]], boxes: list[np.ndarray] | None = None) -> LaneMap:
        """From highway-env lanes (sampled every metre along curves)."""
        return cls([(k, sample_lane(lane), lane.width_at(0.0), m) for k, lane, m in lanes], boxes)

    def query(self, p: np.ndarray, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Lanes whose band (half width + margin) contains point p: (lane numbers, s, r,
        heading), one entry per lane (its nearest segment), r positive to the lane's right."""
        key = (int(math.floor(p[0] / self.cell)), int(math.floor(p[1] / self.cell)))
        cand = self.grid.get(key, self._empty)
        if len(cand) == 0:
            return self._empty, np.zeros(0), np.zeros(0), np.zeros(0)
        rel = p - self.a[cand]
        d = self.d[cand]
        t = (rel * d).sum(1) / self.len2[cand]
        r = (d[:, 0] * rel[:, 1] - d[:, 1] * rel[:, 0]) / self.seg_len[cand]
        # t slightly outside [0, 1] covers the wedge outside a polyline vertex; a point
        # more than END_TOL beyond either end of a lane is not on it (the tolerance closes
        # the seam where two lanes join)
        ok = (t >= -0.1) & (t <= 1.1) & (np.abs(r) <= self.half[cand] + margin)
        ln = self.seg_len[cand]
        ok &= ~((t * ln < -END_TOL) & self.first[cand]) & ~(((t - 1) * ln > END_TOL) & self.last[cand])
        if not ok.any():
            return self._empty, np.zeros(0), np.zeros(0), np.zeros(0)
        cand, t, r = cand[ok], t[ok], r[ok]
        lanes = self.lane_no[cand]
        s = self.s0[cand] + np.clip(t, 0, 1) * self.seg_len[cand]
        order = np.lexsort((np.abs(r), lanes))
        first = np.concatenate([[True], lanes[order][1:] != lanes[order][:-1]])
        pick = order[first]
        return lanes[pick], s[pick], r[pick], self.heading[cand[pick]]

    def in_box(self, p: np.ndarray) -> bool:
        """Inside a junction box (convex polygon)."""
        for box in self.boxes:
            e = np.roll(box, -1, axis=0) - box
            rel = p - box
            cr = e[:, 0] * rel[:, 1] - e[:, 1] * rel[:, 0]
            if (cr >= 0).all() or (cr <= 0).all():
                return True
        return False

    def on_surface(self, p: np.ndarray, margin: float = 0.0) -> bool:
        """On any lane, strip or junction box (the paved area a car can be on)."""
        return len(self.query(p, margin)[0]) > 0 or self.in_box(p)


def simplify(points: np.ndarray, tol: float = 0.01) -> np.ndarray:
    """Indices of a Douglas-Peucker simplification of a polyline (tolerance in metres)."""
    keep = np.zeros(len(points), bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(points) - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        d = points[b] - points[a]
        n = max(float(np.hypot(*d)), 1e-9)
        rel = points[a + 1:b] - points[a]
        dist = np.abs(d[0] * rel[:, 1] - d[1] * rel[:, 0]) / n
        k = int(np.argmax(dist))
        if dist[k] > tol:
            keep[a + 1 + k] = True
            stack += [(a, a + 1 + k), (a + 1 + k, b)]
    return np.nonzero(keep)[0]


class RouteFrame:
    """Arc-length coordinates along a polyline: (s, r) with r positive to the right.

    Projection runs on a simplified copy of the polyline (straight stretches become one
    segment), so it stays cheap for many points; s is the original polyline's arc length.
    """

    def __init__(self, points: np.ndarray):
        self.points = np.asarray(points, float)  # [M, 2]
        seg = np.diff(self.points, axis=0)
        self.seg_len = np.maximum(np.linalg.norm(seg, axis=1), 1e-9)
        self.dirs = seg / self.seg_len[:, None]  # [M-1, 2]
        self.s = np.concatenate([[0.0], np.cumsum(self.seg_len)])  # [M]
        self.length = float(self.s[-1])
        self.heading = np.arctan2(self.dirs[:, 1], self.dirs[:, 0])  # [M-1]
        keep = simplify(self.points)
        self._a = self.points[keep[:-1]]  # [K, 2] simplified segments
        d = self.points[keep[1:]] - self._a
        self._len = np.maximum(np.linalg.norm(d, axis=1), 1e-9)
        self._d = d / self._len[:, None]
        self._s0 = self.s[keep[:-1]]
        self._scale = (self.s[keep[1:]] - self._s0) / self._len  # chord -> arc length

    def project(self, pts: np.ndarray, s_lo: float | None = None, s_hi: float | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest-segment projection of [N, 2] points, optionally onto the part of the
        route between arc lengths s_lo and s_hi: (s, r, dist); s runs on past the ends."""
        pts = np.asarray(pts, float).reshape(-1, 2)
        a, d, ln, s0, sc = self._a, self._d, self._len, self._s0, self._scale
        if s_lo is not None or s_hi is not None:
            lo = -np.inf if s_lo is None else s_lo
            hi = np.inf if s_hi is None else s_hi
            m = (s0 + ln * sc >= lo) & (s0 <= hi)
            if m.any():
                a, d, ln, s0, sc = a[m], d[m], ln[m], s0[m], sc[m]
        rel = pts[:, None, :] - a[None]  # [N, K, 2]
        t = np.clip((rel * d[None]).sum(-1), 0.0, ln[None])  # [N, K]
        foot = a[None] + t[..., None] * d[None]
        dist = np.linalg.norm(pts[:, None, :] - foot, axis=-1)
        k = np.argmin(dist, axis=1)
        n = np.arange(len(pts))
        rr = rel[n, k]
        dk = d[k]
        r = dk[:, 0] * rr[:, 1] - dk[:, 1] * rr[:, 0]
        along = (rr * dk).sum(-1)
        # inside a segment s follows its arc length; past the route's ends it extrapolates
        inner = np.clip(along, 0.0, ln[k])
        s = s0[k] + inner * sc[k] + (along - inner)
        return s, r, dist[n, k]

    def index_at(self, s: float) -> int:
        i = int(np.searchsorted(self.s, s, side="right")) - 1
        return min(max(i, 0), len(self.dirs) - 1)

    def pose(self, s: float, r: float = 0.0) -> tuple[np.ndarray, float]:
        """World point and heading at arc length s (clamped), offset r to the right."""
        i = self.index_at(s)
        d = self.dirs[i]
        p = self.points[i] + d * (s - self.s[i]) + r * np.array([-d[1], d[0]])
        return p, float(self.heading[i])

    def poses(self, s: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Vectorised `pose` positions for arrays s, r ([N])."""
        i = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.dirs) - 1)
        d = self.dirs[i]
        n = np.stack([-d[:, 1], d[:, 0]], axis=1)
        return self.points[i] + d * (s - self.s[i])[:, None] + r[:, None] * n

    def headings(self, s: np.ndarray) -> np.ndarray:
        i = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.dirs) - 1)
        return self.heading[i]
