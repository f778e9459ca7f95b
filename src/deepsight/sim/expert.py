"""The privileged rule-based expert ("our Think2Drive"): full state in, a 2 s trajectory out.

It reads only the Observation's privileged snapshot (every actor, with its intended path)
and the static MapGeometry, and plans in route coordinates (s along the route, r to the
right of it):

1. Lateral: a path = the route shifted by an offset profile d(s) (smooth cosine
   transitions), chosen among candidates: stay in lane; overtake left/right of a static
   blocker (a parked or crashed vehicle, cones, a barrier) through a free neighbouring
   lane (same direction first, else the opposite one between oncoming vehicles); move to
   a neighbouring same-direction lane, slower, to let an emergency vehicle pass; nudge to
   the right when oncoming vehicles invade the lane on a plain road. A candidate is taken
   only when its corridor is free of static objects and its space-time check (below)
   against every moving object passes; an overtake is aborted only before the ego has
   left its lane, and once out it is finished without stopping for oncoming traffic; each
   manoeuvre is held until the obstacle or the emergency vehicle is passed, then the
   expert returns to its lane.
2. Longitudinal: an IDM profile along the path (desired speed = speed limit, slowed ahead
   of curves), following leaders in the corridor and stopping at stop points (static
   obstacles, red lights, yellow ones it can stop for, a stop sign until it has stood for
   1 s). The profile is checked against every moving object's prediction (constant speed
   along its privileged path, 8 s at 0.25 s): an object that would be in the corridor
   near the ego at about the same time (0.75 s of slack; a following gap for one behind)
   adds a stop point before the nearest point it occupies (wait for a gap); a vehicle
   cutting in from the next lane ahead becomes a leader. A wait is held 1 s after its
   conflict was last seen (no dithering at a gap); a merge is waited for before the
   other lane, never inside it; moving through a junction, the ego clears a conflict
   rather than stopping late with its nose in another lane.
3. Output: ego positions at 0.5, 1.0, 1.5, 2.0 s of that profile, in the ego frame, and
   `last_action`, one of docs/data_format.md's expert actions (a nudge to the right is
   reported as `lane_change_right`, the list having no closer word).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deepsight.sim.routes import RouteSpec
from deepsight.sim.scenarios.roads import LaneMap, RouteFrame
from deepsight.sim.state import (
    BARRIER,
    CAR,
    CONE,
    EMERGENCY,
    STOP_SIGN,
    TRAFFIC_LIGHT,
    TRUCK,
    WALKER,
    MapGeometry,
    Observation,
    Trajectory,
)

VEHICLES = (CAR, TRUCK, EMERGENCY)
YIELD_HOLD_S = 1.0  # s a decision to wait for an object is kept after its conflict was last seen
LEFT, RIGHT, STRAIGHT = 1, 2, 3


@dataclass
class ExpertConfig:
    horizon_s: float = 8.0  # space-time check horizon
    dt: float = 0.25  # its time step
    a_max: float = 2.0  # IDM acceleration (m/s^2)
    b_comf: float = 2.5  # IDM comfortable deceleration
    b_max: float = 7.0  # the hardest braking it plans
    time_gap: float = 1.4  # s to a leader
    min_gap: float = 3.0  # m bumper to bumper to a leader at standstill
    stop_gap: float = 1.0  # m front bumper to a stop line
    obstacle_gap: float = 5.0  # m to a static obstacle (room to swing out)
    a_lat: float = 2.0  # m/s^2 in curves
    lat_margin: float = 0.35  # m of clearance beyond the half widths (vehicles)
    walker_margin: float = 1.0  # m (walkers)
    long_margin: float = 2.0  # m bumper gap that counts as a conflict
    time_margin: float = 0.75  # s of slack on both sides of a predicted occupancy
    follow_time: float = 0.7  # s: a same-direction vehicle behind needs this gap
    lane_width: float = 3.5
    change_len: float = 3.0  # s x speed for a lane change (clamped to 12..25 m)
    ev_range: float = 70.0  # m behind where an emergency vehicle is yielded to
    blocker_range: float = 45.0  # m ahead where a static blocker starts an overtake
    nudges: tuple[float, ...] = (0.5, 0.9, 1.3, 1.6)  # m to the right


@dataclass
class Obj:
    """One actor in route coordinates."""

    id: int
    kind: str
    s: float
    r: float
    speed: float
    along: float  # speed along the route direction
    half_len: float  # extent along the route
    half_cross: float  # extent across the route
    static: bool  # not moving now
    parked: bool  # a permanent obstacle (parked/crashed vehicle, cone, barrier): may be passed
    siren: bool
    pred_s: np.ndarray | None = None  # [K] predicted route coordinates (moving objects)
    pred_r: np.ndarray | None = None
    pred_hl: np.ndarray | None = None  # [K] extents along / across the route at those times
    pred_hc: np.ndarray | None = None


@dataclass
class Shift:
    """The offset goes from d0 (before s0) to d1 (after s1) with a cosine blend."""

    s0: float
    s1: float
    d0: float
    d1: float

    def at(self, s: np.ndarray) -> np.ndarray:
        u = np.clip((s - self.s0) / max(self.s1 - self.s0, 1e-6), 0.0, 1.0)
        return self.d0 + (self.d1 - self.d0) * (1 - np.cos(np.pi * u)) / 2


class OffsetPlan:
    """A piecewise offset profile d(s) (0 when empty)."""

    def __init__(self, shifts: list[Shift] | None = None, kind: str = "lane", until: float = math.inf,
                 target: float = 0.0):
        self.shifts = shifts or []
        self.kind = kind  # lane | overtake | ev | nudge
        self.until = until  # route s after which the manoeuvre is over
        self.target = target
        self.full: OffsetPlan | None = None  # an overtake: the whole out-and-back profile

    def at(self, s: np.ndarray) -> np.ndarray:
        s = np.asarray(s, float)
        out = np.zeros_like(s)
        for sh in self.shifts:
            out = np.where(s >= sh.s0, sh.at(s), out)
        return out


class Expert:
    """See the module docstring. `plan(obs)` each step; `last_action` says what it does."""

    def __init__(self, cfg: ExpertConfig | None = None):
        self.cfg = cfg or ExpertConfig()
        self.last_action = "follow_lane"
        self.debug: dict = {}

    # ------------------------------------------------------------------ per route
    def reset(self, route: RouteSpec, geometry: MapGeometry) -> None:
        c = self.cfg
        self.route = route
        self.fr = fr = RouteFrame(geometry.route)
        self.length = fr.length
        limits = np.asarray(geometry.route_speed_limit, float)
        if len(limits) != len(fr.points):
            limits = np.full(len(fr.points), 12.0)
        self.cmds = np.asarray(geometry.route_command, int) if len(geometry.route_command) == len(fr.points) \
            else np.full(len(fr.points), 4)
        # speed envelope: the limit, curvature (a_lat / kappa), and braking ahead of both
        h = np.unwrap(np.concatenate([fr.heading, fr.heading[-1:]]))
        k = np.abs(np.gradient(h, fr.s)) if len(h) > 2 else np.zeros(len(h))
        k = np.convolve(k, np.ones(5) / 5, mode="same")
        v = np.minimum(limits, np.sqrt(c.a_lat / np.maximum(k, 1e-4)))
        for i in range(len(v) - 2, -1, -1):
            v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * 1.5 * (fr.s[i + 1] - fr.s[i])))
        self.v_env = v
        self.v_grid = np.interp(np.arange(0.0, fr.length + 60.0, 0.5), fr.s, v)  # [G] every 0.5 m, for speed
        # neighbouring lanes along the route: same direction, opposite, or none
        driving = [(ln.id, ln.centre, ln.width, ln) for ln in geometry.lanes
                   if ln.kind == "driving" and not ln.id.startswith("junction") and len(ln.centre) >= 2]
        self.lanes = LaneMap(driving)
        shoulders = [(ln.id, ln.centre, ln.width, ln) for ln in geometry.lanes if ln.kind == "shoulder"]
        self.shoulders = LaneMap(shoulders) if shoulders else None
        grid = np.arange(0.0, fr.length + 40.0, 2.0)
        self.side_s = grid
        self.side = {d: np.array([self._lane_kind(s, d) for s in grid]) for d in (-c.lane_width, c.lane_width)}
        # stop lines on the route
        self.lines = []
        for sl in geometry.stop_lines:
            mid = (np.array(sl.a) + np.array(sl.b)) / 2
            s, r, _ = fr.project(mid)
            if abs(r[0]) < 2.5 and 0 < s[0] < fr.length + 5:
                self.lines.append({"s": float(s[0]), "kind": sl.kind, "light": sl.light_id, "served": False,
                                   "stand": 0.0})
        self.s_e = 0.0
        self.plan_d = OffsetPlan()
        self.yielding: dict[int, tuple[float, float]] = {}  # id -> (hold until t, stop s)
        self.v_cap = math.inf
        self.t_prev = None
        self.last_action = "follow_lane"

    def _lane_kind(self, s: float, d: float) -> str:
        p, h = self.fr.pose(s, d)
        _, _, _, heads = self.lanes.query(p)
        if len(heads):
            return "same" if any(math.cos(x - h) > 0.5 for x in heads) else "opposite"
        if self.shoulders is not None and len(self.shoulders.query(p)[0]):
            return "shoulder"
        return "none"

    def side_kind(self, d: float, s0: float, s1: float) -> set[str]:
        arr = self.side[d]
        m = (self.side_s >= s0) & (self.side_s <= s1)
        return set(arr[m]) if m.any() else {"none"}

    # ------------------------------------------------------------------ per step
    def plan(self, obs: Observation) -> Trajectory:
        c = self.cfg
        ego = obs.ego
        fr = self.fr
        dt_obs = obs.t - self.t_prev if self.t_prev is not None else 0.1
        self.t_prev = obs.t
        s_arr, r_arr, _ = fr.project(np.array([ego.x, ego.y]), self.s_e - 5.0, self.s_e + 40.0)
        self.s_e = s_e = max(self.s_e, float(s_arr[0]))
        r_e = float(r_arr[0])
        v = max(ego.speed, 0.0)
        self.half_len, self.half_w = ego.length / 2, ego.width / 2
        K = int(round(c.horizon_s / c.dt))
        self.t_grid = np.arange(K + 1) * c.dt
        objs = self._objects(obs, s_e)

        # ---- lateral decision
        self.v_cap = math.inf
        self.committed = False
        plan = self._lateral(objs, s_e, r_e, v)
        self.plan_d = plan
        d_fn = self._path_offset(plan, s_e, r_e, v)

        # ---- longitudinal profile on that path
        s_prof, v_prof, why = self._longitudinal(objs, d_fn, s_e, v, dt_obs, obs)
        # ---- waypoints at 0.5 s steps
        idx = [int(round(t / c.dt)) for t in (0.5, 1.0, 1.5, 2.0)]
        ss = s_prof[idx]
        pts = fr.poses(ss, d_fn(ss))
        cth, sth = math.cos(ego.yaw), math.sin(ego.yaw)
        dxy = pts - np.array([ego.x, ego.y])
        wps = np.stack([dxy[:, 0] * cth + dxy[:, 1] * sth, -dxy[:, 0] * sth + dxy[:, 1] * cth], 1)
        action = self._action(plan, why, v, v_prof, s_e, r_e)
        self.last_action = action
        self.debug = {"s": s_e, "r": r_e, "why": why, "plan": plan.kind, "v_plan": float(v_prof[4])}
        return Trajectory(wps, 0.5)

    # ------------------------------------------------------------------ perception
    def _objects(self, obs: Observation, s_e: float) -> list[Obj]:
        fr = self.fr
        actors = [a for a in obs.snapshot.actors if a.kind not in (TRAFFIC_LIGHT, STOP_SIGN)
                  and math.hypot(a.x - obs.ego.x, a.y - obs.ego.y) < 130.0]
        if not actors:
            return []
        lo, hi = s_e - 80.0, s_e + 160.0
        pts = np.array([[a.x, a.y] for a in actors])
        ss, rr, _ = fr.project(pts, lo, hi)
        out = []
        t = self.t_grid
        for a, s, r in zip(actors, ss, rr, strict=True):
            if abs(r) > 40:
                continue
            h = fr.pose(float(s))[1]
            rel = a.yaw - h
            cr, sr = abs(math.cos(rel)), abs(math.sin(rel))
            moving = a.speed > 0.3 and a.path is not None and len(a.path) >= 2
            walker = a.kind == WALKER
            parked = a.kind in (CONE, BARRIER) or (a.kind in VEHICLES and a.state == "static")
            static = parked or not moving
            o = Obj(a.id, a.kind, float(s), float(r), a.speed, a.speed * math.cos(rel),
                    cr * a.length / 2 + sr * a.width / 2, sr * a.length / 2 + cr * a.width / 2, static, parked,
                    a.siren)
            if moving:
                path = np.asarray(a.path, float)
                seg = np.diff(path, axis=0)
                ln = np.linalg.norm(seg, axis=1)
                keep = ln > 1e-6
                path = np.vstack([path[:1], path[1:][keep]])
                seg, ln = seg[keep], ln[keep]
                if len(ln) == 0:
                    continue
                cum = np.concatenate([[0.0], np.cumsum(ln)])
                dist = a.speed * t
                if walker:
                    dist = np.minimum(dist, cum[-1])  # a walker stops at the end of its walk
                k = np.clip(np.searchsorted(cum, dist, side="right") - 1, 0, len(ln) - 1)
                p = path[k] + seg[k] / ln[k][:, None] * (dist - cum[k])[:, None]
                ps, pr, _ = fr.project(p, lo, hi)
                rel_k = np.arctan2(seg[k, 1], seg[k, 0]) - fr.headings(ps)
                ck, sk = np.abs(np.cos(rel_k)), np.abs(np.sin(rel_k))
                o.pred_s, o.pred_r = ps, pr
                o.pred_hl = ck * a.length / 2 + sk * a.width / 2
                o.pred_hc = sk * a.length / 2 + ck * a.width / 2
            out.append(o)
        return out

    # ------------------------------------------------------------------ lateral
    def _path_offset(self, plan: OffsetPlan, s_e: float, r_e: float, v: float):
        """d(s): the plan; far from it (> 0.6 m, e.g. after a new decision), blended from
        the ego's current offset over a short distance so the path starts at the car."""
        blend = max(8.0, 1.5 * v)
        d_here = float(plan.at(np.array([s_e]))[0])
        err = r_e - d_here
        if abs(err) < 0.6:
            err = 0.0  # small errors are the follower's to correct

        def d_fn(s: np.ndarray) -> np.ndarray:
            s = np.asarray(s, float)
            u = np.clip((s - s_e) / blend, 0.0, 1.0)
            return plan.at(s) + err * (1 + np.cos(np.pi * u)) / 2

        return d_fn

    def _in_corridor(self, o: Obj, s: np.ndarray, r: np.ndarray, d_fn, half_cross=None) -> np.ndarray:
        margin = self.cfg.walker_margin if o.kind == WALKER else self.cfg.lat_margin
        hc = o.half_cross if half_cross is None else half_cross
        return np.abs(r - d_fn(s)) < self.half_w + hc + margin

    def _occupied(self, o: Obj, d_fn, s_e: float, s_end: float) -> np.ndarray:
        """[K] whether o's predicted footprint is in the corridor of path d_fn."""
        return self._in_corridor(o, o.pred_s, o.pred_r, d_fn, o.pred_hc) & (o.pred_s > s_e - 25.0) & \
            (o.pred_s < s_end)

    def _static_blockers(self, objs: list[Obj], d_fn, s0: float, s1: float) -> list[Obj]:
        return [o for o in objs if o.parked and s0 <= o.s + o.half_len and o.s - o.half_len <= s1
                and self._in_corridor(o, np.array([o.s]), np.array([o.r]), d_fn)[0]]

    def _lateral(self, objs: list[Obj], s_e: float, r_e: float, v: float) -> OffsetPlan:
        c = self.cfg
        plan = self.plan_d
        zero = lambda s: np.zeros_like(np.asarray(s, float))  # noqa: E731
        L_ch = float(np.clip(c.change_len * max(v, 4.0), 12.0, 25.0))
        # an ongoing manoeuvre: keep it until it is over, then return to the lane
        if plan.kind in ("overtake", "ev"):
            if plan.kind == "ev":
                ev = next((o for o in objs if o.siren and o.kind == EMERGENCY and not o.static), None)
                if ev is None or ev.s - ev.half_len > s_e + self.half_len + 8.0:
                    plan.until = min(plan.until, s_e)
                else:
                    self.v_cap = max(ev.along - 4.0, 3.0)  # slow down so that it gets past
            if plan.kind == "overtake":
                sh = plan.shifts[0]
                self.committed = abs(r_e) > 1.0 or s_e > (sh.s0 + sh.s1) / 2
                if not self.committed and plan.full is not None and \
                        not self._feasible(plan.full, objs, s_e, v, check_static=True):
                    return OffsetPlan()  # abort before leaving the lane: wait behind the obstacle
            if s_e >= plan.until and len(plan.shifts) == 1:
                ret = OffsetPlan([Shift(s_e, s_e + L_ch, plan.target, 0.0)], "return", s_e + L_ch)
                # back into the lane: oncoming traffic is a reason to hurry, not to stay out
                if self._feasible(ret, objs, s_e, v, check_static=True, skip_opposite=True):
                    return ret
            return plan
        if plan.kind == "return":
            if s_e < plan.until:
                return plan
            plan = OffsetPlan()
        # a static blocker in the lane ahead: overtake through a free neighbouring lane
        blockers = self._static_blockers(objs, zero, s_e, s_e + c.blocker_range)
        if blockers:
            s_b0 = min(o.s - o.half_len for o in blockers)
            # the cluster: static objects in the lane with gaps under 15 m
            cluster = sorted(self._static_blockers(objs, zero, s_b0, s_b0 + 80.0), key=lambda o: o.s)
            s_b1 = cluster[0].s + cluster[0].half_len
            for o in cluster[1:]:
                if o.s - o.half_len - s_b1 > 15.0:
                    break
                s_b1 = max(s_b1, o.s + o.half_len)
            start = max(s_e, s_b0 - L_ch - 4.0)
            if start <= s_e + 1.0:
                back = s_b1 + self.half_len + 5.0
                for d in self._overtake_sides(start, back + L_ch):
                    cand = OffsetPlan([Shift(start, start + L_ch, 0.0, d)], "overtake", back, d)
                    full = OffsetPlan([Shift(start, start + L_ch, 0.0, d), Shift(back, back + L_ch, d, 0.0)],
                                      "overtake", back, d)
                    if self._feasible(full, objs, s_e, v, check_static=True):
                        cand.full = full
                        return cand
            return plan
        # an emergency vehicle behind in the lane: make room in a same-direction lane
        ev = next((o for o in objs if o.siren and o.kind == EMERGENCY and not o.static
                   and -c.ev_range < o.s - s_e < 0 and abs(o.r) < 2.0), None)
        if ev is not None:
            for d in (c.lane_width, -c.lane_width):
                if self.side_kind(d, s_e, s_e + 60.0) == {"same"}:
                    cand = OffsetPlan([Shift(s_e, s_e + L_ch, 0.0, d)], "ev", math.inf, d)
                    if self._feasible(cand, objs, s_e, v, check_static=True, ignore=ev.id):
                        return cand
        # oncoming vehicles invading the lane (on a plain road, not crossing at a
        # junction): nudge right as little as needed, slower, until they have passed
        onc = [o for o in objs if not o.static and o.pred_s is not None and o.along < -0.8 * o.speed
               and -8 < o.s - s_e < 90 and abs(o.r) < c.lane_width + 1.0 and self._plain_road(s_e, o.s + 10.0)]
        held = plan.target if plan.kind == "nudge" else 0.0
        if onc:
            L_n = max(10.0, 1.5 * v)
            d_now = float(plan.at(np.array([s_e]))[0])
            best = c.nudges[-1]
            for d in (0.0,) + c.nudges:
                cand = OffsetPlan([Shift(s_e, s_e + L_n, d_now, d)], "nudge", s_e + 60.0, d)
                if self._feasible(cand, onc, s_e, v, check_static=False, only_opposite=True):
                    best = d
                    break
            best = max(best, held)  # never narrow the gap while they are still coming
            if best > 0:
                self.v_cap = 0.7 * float(self.v_env[min(self.fr.index_at(s_e), len(self.v_env) - 1)])
                if plan.kind == "nudge" and best == plan.target:
                    return plan  # keep the shift already under way (a new one would restart it)
                return OffsetPlan([Shift(s_e, s_e + L_n, d_now, best)], "nudge", s_e + 60.0, best)
        if plan.kind == "nudge":
            return OffsetPlan([Shift(s_e, s_e + 15.0, plan.target, 0.0)], "return", s_e + 15.0)
        return OffsetPlan()

    def _plain_road(self, s0: float, s1: float) -> bool:
        """No junction on the route between s0 and s1."""
        i0, i1 = self.fr.index_at(s0), min(self.fr.index_at(s1) + 1, len(self.cmds))
        return bool(np.all(self.cmds[i0:i1] == 4))

    def _overtake_sides(self, s0: float, s1: float) -> list[float]:
        """Neighbouring lanes usable for passing: same-direction ones first."""
        w = self.cfg.lane_width
        out = []
        for kind in ("same", "opposite"):
            for d in (-w, w):
                kinds = self.side_kind(d, s0, s1)
                if kinds <= {kind, "same"} and kind in kinds:
                    out.append(d)
        return out

    def _feasible(self, plan: OffsetPlan, objs: list[Obj], s_e: float, v: float, check_static: bool,
                  ignore: int | None = None, only_opposite: bool = False, skip_opposite: bool = False) -> bool:
        """No static object in the plan's corridor and no space-time conflict with a
        moving object along it (at the planned speed profile)."""
        d_fn = lambda s: plan.at(np.asarray(s, float))  # noqa: E731
        end = plan.until + 10.0 if math.isfinite(plan.until) else s_e + 80.0
        if check_static:
            if any(o.id != ignore for o in self._static_blockers(objs, d_fn, s_e - 2.0, end)):
                return False
        s_prof, _ = self._profile(s_e, v, [], [], d_fn)
        for o in objs:
            if o.static or o.pred_s is None or o.id == ignore:
                continue
            if (only_opposite and o.along > -0.5) or (skip_opposite and o.along < -0.5):
                continue
            if self._conflict(o, s_prof, d_fn, s_e, end) is not None:
                return False
        return True

    # ------------------------------------------------------------------ longitudinal
    def _profile(self, s0: float, v0: float, leaders: list[tuple[float, float]], stops: list[float],
                 d_fn=None) -> tuple[np.ndarray, np.ndarray]:
        """IDM along the path: `leaders` (rear s, speed along), `stops` (ego centre s)."""
        c = self.cfg
        K = len(self.t_grid) - 1
        s_out, v_out = np.zeros(K + 1), np.zeros(K + 1)
        s, v = s0, v0
        s_out[0], v_out[0] = s, v
        sq = 2 * math.sqrt(c.a_max * c.b_comf)
        grid, last = self.v_grid, len(self.v_grid) - 1
        for k in range(1, K + 1):
            t = self.t_grid[k - 1]
            v0_des = max(min(float(grid[min(max(int(s * 2.0), 0), last)]), self.v_cap), 0.5)
            a = c.a_max * (1 - (v / v0_des) ** 4)
            for s_rear, vl in leaders:
                gap = s_rear + vl * t - (s + self.half_len)
                s_star = c.min_gap + v * c.time_gap + v * (v - vl) / sq
                a = min(a, c.a_max * (1 - (v / v0_des) ** 4 - (max(s_star, 0) / max(gap, 0.1)) ** 2))
            for st in stops:
                gap = st - s + 0.5
                s_star = 0.5 + v * 1.0 + v * v / sq
                a = min(a, c.a_max * (1 - (v / v0_des) ** 4 - (s_star / max(gap, 0.05)) ** 2))
            a = max(a, -c.b_max)
            v_new = max(0.0, v + a * c.dt)
            s += (v + v_new) / 2 * c.dt
            v = v_new
            s_out[k], v_out[k] = s, v
        return s_out, v_out

    def _conflict(self, o: Obj, s_prof: np.ndarray, d_fn, s_e: float, s_end: float,
                  extra_time: float = 0.0) -> tuple[int, float, float] | None:
        """Where the ego's profile meets o's predicted motion: (time index, the nearest
        corridor s ahead of the ego in that occupancy run, the run's first corridor s),
        or None."""
        c = self.cfg
        inside = self._occupied(o, d_fn, s_e, s_end)
        if not inside.any():
            return None
        dt_margin = c.time_margin + extra_time + (0.75 if o.kind == WALKER else 0.0)
        n = int(math.ceil(dt_margin / c.dt))
        K = len(s_prof)
        # the object behind the ego in the same direction needs a following gap
        same_dir = o.along > 0.5
        for k in np.nonzero(inside)[0]:
            ko = slice(max(0, k - n), min(K, k + n + 1))
            ds = s_prof[ko] - o.pred_s[k]  # ego centre minus object centre
            need = self.half_len + o.pred_hl[k] + c.long_margin
            if same_dir:
                ahead = ds > 0
                need_arr = np.where(ahead, need + c.follow_time * max(o.along, 0.0), need)
                hit = np.any(np.abs(ds) < need_arr)
            else:
                hit = np.any(np.abs(ds) < need)
            if hit:
                # where to stop: before the nearest point ahead of the ego that o occupies
                # in this run (consecutive times in the corridor) around k
                a = b = k
                while a > 0 and inside[a - 1]:
                    a -= 1
                while b < len(inside) - 1 and inside[b + 1]:
                    b += 1
                rear = o.pred_s[a:b + 1] - o.pred_hl[a:b + 1]
                ahead = rear[rear > s_e + self.half_len + 0.3]
                return k, float(ahead.min() if len(ahead) else o.pred_s[k] - o.pred_hl[k]), float(rear.min())
        return None

    def _longitudinal(self, objs: list[Obj], d_fn, s_e: float, v: float, dt_obs: float, obs: Observation):
        c = self.cfg
        leaders, stops, why = [], [], "free"
        leader_ids: set[int] = set()
        s_end = s_e + 90.0
        # leaders and static obstacles in the corridor ahead
        for o in objs:
            if o.s + o.half_len < s_e:
                continue
            here = self._in_corridor(o, np.array([o.s]), np.array([o.r]), d_fn)[0]
            if not here:
                continue
            if o.parked or (o.static and o.kind not in VEHICLES):
                gap = c.obstacle_gap if o.parked else c.min_gap
                stops.append(o.s - o.half_len - gap - self.half_len)
                why = "obstacle"
                leader_ids.add(o.id)
            elif o.s > s_e and (o.static or o.along > 0.5):
                leaders.append((o.s - o.half_len, max(o.along, 0.0)))  # a standing one is a leader at 0 m/s
                leader_ids.add(o.id)
        # traffic rules
        for ln in self.lines:
            front = s_e + self.half_len
            if ln["s"] < front - 0.5:
                continue
            stop_at = ln["s"] - c.stop_gap - self.half_len
            if ln["kind"] == "light":
                state = obs.snapshot.lights.get(ln["light"], "green")
                dist = max(ln["s"] - front, 0.01)
                if state == "red" or (state == "yellow" and v * v / (2 * dist) < 3.5):
                    stops.append(stop_at)
                    why = "red_light" if state == "red" else "yellow_light"
            elif not ln["served"]:
                if v < 0.05 and ln["s"] - front < c.stop_gap + 2.5:
                    ln["stand"] += dt_obs
                    if ln["stand"] >= 1.0:
                        ln["served"] = True
                if not ln["served"]:
                    stops.append(stop_at)
                    why = "stop_sign"
        # space-time gating against moving objects. A decision to wait for an object is
        # held for YIELD_HOLD_S after its conflict was last seen (no dithering at a gap).
        i_front = min(self.fr.index_at(s_e + self.half_len), len(self.cmds) - 1)
        in_junction = int(self.cmds[i_front]) in (LEFT, RIGHT, STRAIGHT)
        held = {k: sv for k, sv in self.yielding.items() if obs.t < sv[0] and sv[1] - s_e >= -0.5
                and v * v / (2 * max(sv[1] - s_e, 0.05)) <= c.b_max}
        for _, stop in held.values():
            stops.append(stop)
            why = "yield"
        s_prof, v_prof = self._profile(s_e, v, leaders, stops, d_fn)
        for _ in range(4):
            added = False
            for o in objs:
                if o.static or o.pred_s is None:
                    continue
                if o.id in leader_ids:
                    continue
                if self.committed and o.along < -0.5:
                    continue  # out in the opposite lane: finish the pass, do not stop in it
                extra = 0.5 if o.id in self.yielding else 0.0
                hit = self._conflict(o, s_prof, d_fn, s_e, s_end, extra)
                if hit is None:
                    if o.id not in held:
                        self.yielding.pop(o.id, None)
                    continue
                beside = abs(o.r - float(d_fn(np.array([o.s]))[0])) < c.lane_width + o.half_cross + self.half_w
                if o.along > 0.9 * o.speed and beside and o.s - o.half_len > s_e + self.half_len:
                    # cutting in from the next lane, ahead of the ego: follow it already
                    leaders.append((o.s - o.half_len, o.along))
                    leader_ids.add(o.id)
                    why = "merge_follow"
                else:
                    ref = hit[1]
                    if o.along > 0.5 and o.s < s_e + self.half_len:
                        # it comes up from behind into the ego's path (a merge): wait before
                        # its lane, but once in it, stopping would only block it: go on
                        if s_e + self.half_len > hit[2] + 1.0:
                            continue
                        ref = hit[2]
                    # stop before the nearest point it occupies: 2 m short of it (3.5 m for a
                    # walker), or at 0.5 m when that is too late; if neither can be made, commit.
                    # Already moving through a junction, a vehicle gets no late stop: halting
                    # there would leave the ego's nose in its lane (commit and clear instead)
                    if o.kind == WALKER:
                        margins = (3.5, 0.5)
                    elif in_junction and v > 1.0:
                        margins = (2.0,)
                    else:
                        margins = (2.0, 0.5)
                    for margin in margins:
                        stop = ref - self.half_len - margin
                        if stop - s_e >= -0.5 and v * v / (2 * max(stop - s_e, 0.05)) <= c.b_max:
                            stops.append(stop)
                            self.yielding[o.id] = (obs.t + YIELD_HOLD_S, stop)
                            why = "yield_walker" if o.kind == WALKER else "yield"
                            break
                    else:
                        continue
                added = True
            if not added:
                break
            s_prof, v_prof = self._profile(s_e, v, leaders, stops, d_fn)
        return s_prof, v_prof, why

    # ------------------------------------------------------------------ labels
    def _action(self, plan: OffsetPlan, why: str, v: float, v_prof: np.ndarray, s_e: float, r_e: float) -> str:
        if plan.kind == "ev":
            return "yield_emergency"
        if plan.kind == "overtake":
            return "overtake_left" if plan.target < 0 else "overtake_right"
        if plan.kind == "return":
            return "return_to_lane"
        if plan.kind == "nudge":
            return "lane_change_right" if plan.target > 0 else "lane_change_left"
        v_next = float(v_prof[4])  # planned speed in 1 s
        if why in ("yield", "yield_walker") and v_next < 1.0:
            return "wait_gap"
        if v_next < 0.5 and v < 1.0:
            return "stop"
        if v_next < v - 1.0:
            return "decelerate"
        i = self.fr.index_at(s_e + 8.0)
        cmd = int(self.cmds[min(i, len(self.cmds) - 1)])
        if cmd == LEFT:
            return "turn_left"
        if cmd == RIGHT:
            return "turn_right"
        if v_next > v + 1.0:
            return "accelerate"
        return "follow_lane"
