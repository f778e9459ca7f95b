"""Bench2Drive's route criteria, computed on the embedded world each step.

Each test follows the CARLA leaderboard criterion of the same name; thresholds are
`WorldConfig` fields (documented there) and messages are CARLA's own strings:

- route completion: the furthest route point passed (ego location minus the point, dotted
  with the route direction, > 0) within a 10-point window; the route is complete above 99 %
  within 10 m of its end (leaderboard's RouteCompletionTest);
- collisions: the ego's footprint against every object's (bounding-circle rejection, then
  a separating-axis test of the two rectangles); vehicles -> `collisions_vehicle`, walkers
  -> `collisions_pedestrian`, everything else (cones, barriers, poles, the road edge) ->
  `collisions_layout`; one event per contact, and the same object is not counted again
  within `collision_repeat_s` or within 3 m of where it was last counted;
- red light: the ego's tail point (0.4 length behind its centre) crosses a stop line on
  its route while that light is red;
- stop sign: passing a stop line without having been below `stop_speed` while the front
  bumper was within `stop_zone_m` of it;
- outside route lanes: metres driven with the centre on an opposite-direction lane (not
  inside a junction, not where the scenario allows borrowing it) or farther than
  `allowed_out_m` from every same-direction lane; reported once, as a percentage of the
  completed route (which scales the penalty);
- failure to yield to an emergency vehicle: when the ego leaves the scenario window (or
  the route ends) the emergency vehicle is still behind it;
- scenario timeout: the ego spends more than `scenario_timeout_s` in the scenario window;
- blocked (`blocked_s` below `blocked_speed`), route timeout (`route_timeout_s` of game
  time), route deviation (farther than `deviation_m` from the route): these end the route;
- efficiency: at each 1/20 of the route, "Average speed is X% of the surrounding
  traffic's one" with X = 100 * mean ego speed / mean reference speed over that segment;
  the reference at a step is the mean speed of moving vehicles (> `moving_speed`) within
  `traffic_radius_m`, or the lane's speed limit when there is none.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from deepsight.geometry import box_corners, rects_overlap
from deepsight.metrics.bench2drive import INFRACTION_KEYS
from deepsight.sim.scenarios.actors import Prop, Traffic, Walker
from deepsight.sim.state import CAR, EMERGENCY, TRUCK, WALKER

if TYPE_CHECKING:
    from deepsight.sim.world import World

VEHICLE_KINDS = (CAR, TRUCK, EMERGENCY)
CONTACT_M = 0.1  # m
EDGE_TYPE = "static.guardrail"  # what the road edge is called in messages (CARLA map props have id 0)


def _at(p: np.ndarray) -> str:
    return f"(x={round(float(p[0]), 3)}, y={round(float(p[1]), 3)}, z=0.0)"


class InfractionMonitor:
    """Runs every route criterion on one world; `events` holds the messages per key."""

    WINDOW = 10  # route points searched ahead for completion (1 m apart)

    def __init__(self, w: World):
        self.cfg = w.cfg
        self.events: dict[str, list[str]] = {k: [] for k in INFRACTION_KEYS}
        fr = w.frame_route
        self.length = fr.length
        self.idx = 0
        self.route_s = 0.0
        self.s_live = 0.0  # continuous projection of the ego centre
        self.completed = False
        self.failure = ""
        self.last_hit: dict[int, tuple[float, np.ndarray]] = {}
        self.contacts: set[int] = set()
        self.ran: set[int] = set()
        self.stops = {rl.actor_id: {"stopped": False, "done": False} for rl in w.rules.lines if rl.kind == "stop"}
        self.outside_m = 0.0
        self.blocked_t = 0.0
        self.scenario_t0: float | None = None
        self.scenario_out = False
        self.ev_checked = False
        self.ck_dist = self.length / self.cfg.speed_checkpoints
        self.ck_from = 0.0
        self.ck_ego = self.ck_ref = 0.0
        self.ck_n = 0
        self.finalized = False
        self.edge_contact = False

    # ------------------------------------------------------------------ per step
    def update(self, w: World) -> None:
        cfg = self.cfg
        e = w.ego
        fr = w.frame_route
        p = e.position
        prev_s_live = self.s_live
        # route completion (leaderboard: furthest passed point in a small window)
        for k in range(self.idx, min(self.idx + self.WINDOW + 1, len(fr.points))):
            d = fr.dirs[min(k, len(fr.dirs) - 1)]
            if np.dot(p - fr.points[k], d) > 0:
                self.idx = k
        self.route_s = float(fr.s[self.idx])
        s_live, r_live, dist = fr.project(p, self.route_s - 10.0, self.route_s + 40.0)
        self.s_live = float(s_live[0])
        if self.route_s / self.length > 0.99 and np.linalg.norm(p - fr.points[-1]) < 10.0:
            self.route_s = self.length
            self.completed = True
        # route deviation
        if dist[0] > cfg.deviation_m:
            self._fail("route_dev", "Agent deviated from the route", f"Agent deviated from the route at {_at(p)}")
        self._collisions(w)
        self._lights_and_stops(w, prev_s_live)
        self._outside(w, r_live[0])
        self._scenario(w)
        self._efficiency(w)
        # blocked and timeout end the route
        self.blocked_t = self.blocked_t + cfg.dt if w.ego_speed < cfg.blocked_speed else 0.0
        if self.blocked_t >= cfg.blocked_s - 1e-9 and not self.completed:
            self._fail("vehicle_blocked", "Agent got blocked", f"Agent got blocked at {_at(p)}")
        if w.t >= cfg.route_timeout_s - 1e-9 and not self.completed:
            self._fail("route_timeout", "Agent timed out", "Route timeout.")
        if self.completed or self.failure:
            self.finalize(w)

    def _fail(self, key: str, failure: str, message: str) -> None:
        if not self.failure:
            self.failure = failure
            self.events[key].append(message)

    def _collisions(self, w: World) -> None:
        e = w.ego
        # highway-env's collision response keeps solid objects just touching the ego, so
        # contact is tested on a footprint grown by CONTACT_M
        ego_c = box_corners(e.position[0], e.position[1], e.heading, e.LENGTH + 2 * CONTACT_M, e.WIDTH + 2 * CONTACT_M)
        r_ego = e.diagonal / 2
        touching: set[int] = set()
        touched = e.touched  # contacts highway-env resolved within this step's physics
        for obj in [v for v in w.vehicles if v is not e] + [o for o in w.objects if o.collidable]:
            if obj.info.id not in touched:
                if np.linalg.norm(obj.position - e.position) > r_ego + obj.diagonal / 2 + CONTACT_M:
                    continue
                if not rects_overlap(ego_c, box_corners(obj.position[0], obj.position[1], obj.heading,
                                                         obj.LENGTH, obj.WIDTH)):
                    continue
            info = obj.info
            touching.add(info.id)
            if isinstance(obj, Walker):
                obj.knocked = True  # a person that was hit stops (and is no longer in the way)
                obj.collidable = False
            elif isinstance(obj, Prop) and not obj.solid:
                obj.knocked = True  # a cone knocked over
                obj.collidable = False
            key = ("collisions_vehicle" if info.kind in VEHICLE_KINDS else
                   "collisions_pedestrian" if info.kind == WALKER else "collisions_layout")
            self._hit(w, info.id, key, info.type_id)
        if w.edge_contact:
            touching.add(0)
            self._hit(w, 0, "collisions_layout", EDGE_TYPE)
        self.contacts = touching

    def _hit(self, w: World, obj_id: int, key: str, type_id: str) -> None:
        if obj_id in self.contacts:
            return  # the same contact continues
        last = self.last_hit.get(obj_id)
        p = w.ego.position
        if last is not None and (w.t - last[0] < self.cfg.collision_repeat_s or np.linalg.norm(p - last[1]) < 3.0):
            return  # as the leaderboard: not again within 5 s or within 3 m of the last one
        self.last_hit[obj_id] = (w.t, p.copy())
        self.events[key].append(
            f"Agent collided against object with type={type_id} and id={obj_id} at {_at(w.ego.position)}")

    def _lights_and_stops(self, w: World, prev_s: float) -> None:
        e = w.ego
        tail_prev, tail = prev_s - 0.4 * e.LENGTH, self.s_live - 0.4 * e.LENGTH
        front = self.s_live + e.LENGTH / 2
        for rl in w.rules.lines:
            if rl.route_s is None:
                continue
            line = rl.route_s
            pole = rl.spec.pole
            if rl.kind == "light":
                if rl.actor_id not in self.ran and tail_prev < line <= tail and w.rules.light_state(rl.actor_id) == "red":
                    self.ran.add(rl.actor_id)
                    self.events["red_light"].append(f"Agent ran a red light {rl.actor_id} at {_at(pole)}")
                continue
            st = self.stops[rl.actor_id]
            if st["done"]:
                continue
            if line - self.cfg.stop_zone_m <= front and self.s_live <= line + 1.0 and w.ego_speed < self.cfg.stop_speed:
                st["stopped"] = True
            if self.s_live > line + 1.0:
                st["done"] = True
                if not st["stopped"]:
                    self.events["stop_infraction"].append(f"Agent ran a stop with id={rl.actor_id} at {_at(pole)}")

    def _outside(self, w: World, r_route: float) -> None:
        e = w.ego
        moved = float(np.linalg.norm(e.position - w.prev_step_pos))
        if moved <= 0:
            return
        route_heading = w.frame_route.pose(self.s_live)[1]
        nos, _, _, heads = w.net_map.query(e.position)
        same = wrong = False
        for no, lane_h in zip(nos, heads, strict=True):
            if w.net_map.metas[no].junction:
                same = True
                break
            if math.cos(lane_h - route_heading) > 0:
                same = True
            else:
                wrong = True
        if same or w.surface.in_box(e.position):
            return
        if not wrong:
            # off every lane: fine while within allowed_out_m of a same-direction lane
            _, _, _, heads = w.net_map.query(e.position, margin=self.cfg.allowed_out_m)
            if any(math.cos(h - route_heading) > 0 for h in heads):
                return
        elif any(a <= self.s_live <= b for a, b in w.scenario.wrong_lane_ok):
            return  # borrowing the opposite lane is the task here
        self.outside_m += moved

    def _scenario(self, w: World) -> None:
        win = w.scenario.window
        if win is None:
            return
        if self.scenario_t0 is None and self.s_live >= win[0]:
            self.scenario_t0 = w.t
        if self.scenario_t0 is not None and not self.scenario_out:
            if self.s_live >= win[1]:
                self.scenario_out = True
                self._ev_check(w)
            elif w.t - self.scenario_t0 > self.cfg.scenario_timeout_s:
                self.scenario_out = True
                self.events["scenario_timeouts"].append("Agent timed out a scenario")

    def _ev_check(self, w: World) -> None:
        ev = w.scenario.ev
        if ev is None or self.ev_checked:
            return
        self.ev_checked = True
        if ev not in w.vehicles:
            return  # it drove on and left the map: it got past
        fwd = np.array([math.cos(ev.heading), math.sin(ev.heading)])
        if np.dot(fwd, w.ego.position - ev.position) > 0:
            self.events["yield_emergency_vehicle_infractions"].append("Agent failed to yield to an emergency vehicle")

    def _efficiency(self, w: World) -> None:
        cfg = self.cfg
        speeds = [v.speed for v in w.vehicles
                  if isinstance(v, Traffic) and v.speed > cfg.moving_speed
                  and np.linalg.norm(v.position - w.ego.position) < cfg.traffic_radius_m]
        ref = float(np.mean(speeds)) if speeds else float(w.route_limits[min(self.idx, len(w.route_limits) - 1)])
        self.ck_ego += w.ego_speed
        self.ck_ref += ref
        self.ck_n += 1
        if self.route_s - self.ck_from > self.ck_dist:
            self._checkpoint()
            self.ck_from = self.route_s

    def _checkpoint(self) -> None:
        if self.ck_n and self.ck_ref > 0:
            x = round(self.ck_ego / self.ck_ref * 100, 2)
        else:
            x = 100.0
        self.events["min_speed_infractions"].append(f"Average speed is {x}% of the surrounding traffic's one")
        self.ck_ego = self.ck_ref = 0.0
        self.ck_n = 0

    # ------------------------------------------------------------------ end of route
    def finalize(self, w: World) -> None:
        if self.finalized:
            return
        self.finalized = True
        if self.route_s / self.length > 0.95 and self.ck_n:
            self._checkpoint()  # routes end at ~99 %: record the last segment (leaderboard)
        if w.scenario.ev is not None and self.scenario_t0 is not None:
            self._ev_check(w)
        if self.outside_m > 0:
            pct = self.outside_percent()
            self.events["outside_route_lanes"].append(
                f"Agent went outside its route lanes for about {round(self.outside_m, 3)} meters "
                f"({round(pct, 2)}% of the completed route)")

    def completion(self) -> float:
        return 100.0 if self.completed else 100.0 * self.route_s / self.length

    def outside_percent(self) -> float:
        done = self.completion() / 100.0 * self.length
        return min(100.0, 100.0 * self.outside_m / done) if done > 0 else 0.0

    def status(self, stopped: str | None = None) -> str:
        if self.failure:
            return f"Failed - {self.failure}"
        if self.completed:
            return "Completed"
        return stopped or "Started"
