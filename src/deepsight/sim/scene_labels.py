"""Privileged scene labels: what a step of the embedded world shows near the ego, named
with the CoT cue vocabulary (`deepsight.conventions.CUES`, docs/data_format.md).

The world attaches them to every observation (`Observation.scene_labels`); the collector
writes them into each clip's annotations (adding `expert_action`) and the scene annotator
turns them into CoT text. They read the world's public state only.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from deepsight.conventions import LANEFOLLOW, LEFT, RIGHT, STRAIGHT
from deepsight.sim.state import BARRIER, CAR, CONE, EMERGENCY, TRUCK, WALKER, Snapshot

if TYPE_CHECKING:
    from deepsight.sim.world import World


def _where(ds: float, r: float) -> str:
    if abs(r) < 2.5:
        return "ahead" if ds >= 0 else "behind"
    if ds < -3.0:
        return "behind"
    return "right" if r > 0 else "left"


def scene_labels(w: World, snap: Snapshot) -> dict:
    """Privileged cues (docs/data_format.md names) within label_ahead_m / label_behind_m.

    `details[cue] = {"position": ahead|behind|left|right, "distance": m}` for the nearest
    instance of each cue, plus the ego's speed and the speed limit."""
    cfg = w.cfg
    fr = w.frame_route
    s_ego = w.monitor.s_live
    half_len = w.ego.LENGTH / 2
    ahead, behind = cfg.label_ahead_m, cfg.label_behind_m
    i = fr.index_at(s_ego)
    found: dict[str, tuple[float, str]] = {}

    def cue(name: str, dist: float, pos: str) -> None:
        if name not in found or dist < found[name][0]:
            found[name] = (dist, pos)

    actors = snap.actors
    if actors:
        pts = np.array([[a.x, a.y] for a in actors])
        ss, rr, _ = fr.project(pts, s_ego - 40.0, s_ego + 80.0)
        half_lane = 1.75
        for a, s, r in zip(actors, ss, rr, strict=True):
            ds = float(s - s_ego)
            if not (-behind <= ds <= ahead + half_len) or abs(r) > 15:
                continue
            dist = float(math.hypot(a.x - snap.ego.x, a.y - snap.ego.y))
            pos = _where(ds, float(r))
            h_route = fr.pose(float(s))[1]
            rel = a.yaw - h_route
            in_lane = abs(r) < half_lane + a.width / 2
            ahead_of_ego = ds > 0
            moving = a.speed > 0.5
            if a.kind == EMERGENCY and a.siren:
                cue("emergency_vehicle", dist, pos)
            if a.kind in (CONE, BARRIER) and ahead_of_ego and abs(r) < 6:
                cue("construction_zone", dist, pos)
            static = (a.kind in (CAR, TRUCK, EMERGENCY) and a.state == "static") or a.kind in (CONE, BARRIER)
            if a.kind in (CAR, TRUCK, EMERGENCY) and a.state == "static" and ahead_of_ego and abs(r) < 4.5:
                cue("parked_obstacle", dist, pos)
            if static and ahead_of_ego and in_lane:
                cue("blocked_lane", dist, "ahead")
            if a.kind in (CAR, TRUCK, EMERGENCY) and moving and ahead_of_ego and math.cos(rel) < -0.5 and abs(r) < 9:
                cue("oncoming_traffic", dist, pos)
            if a.kind == WALKER and a.path is not None and moving and ds > -half_len and abs(r) < 9:
                cue("walker_crossing", dist, pos)
            if a.kind in (CAR, TRUCK, EMERGENCY) and a.state != "static" and math.cos(rel) > 0.5:
                if in_lane and ahead_of_ego and a.accel < -2.0 and ds < ahead:
                    cue("lead_vehicle_braking", dist, "ahead")
                if not in_lane and a.path is not None and len(a.path) > 1:
                    # its intended path enters the ego's lane: within 25 m of it from a
                    # parallel lane on a plain road, a cut-in; otherwise (a converging lane,
                    # a junction) merging traffic
                    path = a.path
                    ps, pr, _ = fr.project(path, s_ego - 40.0, s_ego + 80.0)
                    enter = np.nonzero((np.abs(pr) < 1.2) & (ps > s_ego - behind) & (ps < s_ego + ahead))[0]
                    if len(enter):
                        along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
                        k = int(enter[0])
                        # a lane change: the path leaves its heading sideways by a metre
                        # within 15 m (a lane-following path runs straight on)
                        j = min(int(np.searchsorted(along, 15.0)), len(path) - 1)
                        off = path[j] - path[0]
                        side = abs(-math.sin(a.yaw) * off[0] + math.cos(a.yaw) * off[1])
                        plain = all(int(w.route_cmds[fr.index_at(x)]) == LANEFOLLOW for x in (s_ego, float(s)))
                        if plain and side > 1.0 and along[k] < 25.0 and -3.0 < ds < 30.0:
                            cue("cut_in", dist, pos)
                        elif moving:
                            cue("merging_traffic", dist, pos)
    for rl in w.rules.lines:
        if rl.route_s is None:
            continue
        d = rl.route_s - (s_ego + half_len)
        if -half_len <= d <= ahead:
            if rl.kind == "stop":
                if not w.monitor.stops[rl.actor_id]["done"]:
                    cue("stop_sign", max(d, 0.0), "ahead")
            else:
                state = w.rules.light_state(rl.actor_id)
                cue(f"{state}_light", max(d, 0.0), "ahead")
    k0, k1 = i, min(len(w.route_cmds), fr.index_at(s_ego + ahead) + 1)
    junction = np.nonzero(np.isin(w.route_cmds[k0:k1], (LEFT, RIGHT, STRAIGHT)))[0]
    if len(junction):
        cue("junction", float(fr.s[k0 + junction[0]] - s_ego), "ahead")
    order = ("emergency_vehicle", "construction_zone", "parked_obstacle", "blocked_lane", "oncoming_traffic",
             "stop_sign", "red_light", "yellow_light", "green_light", "walker_crossing",
             "lead_vehicle_braking", "cut_in", "merging_traffic", "junction")
    cues = [c for c in order if c in found]
    details: dict = {c: {"position": found[c][1], "distance": round(found[c][0], 1)} for c in cues}
    details["ego_speed"] = round(w.ego_speed, 2)
    details["speed_limit"] = float(w.route_limits[min(i, len(w.route_limits) - 1)])
    return {"scenario": w.route.scenario, "cues": cues, "details": details}
