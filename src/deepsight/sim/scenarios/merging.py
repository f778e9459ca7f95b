"""Merging: the ego joins or crosses a stream of traffic (ramps, junction turns into flows)."""

from __future__ import annotations

import math

import numpy as np
from highway_env.road.lane import LineType, StraightLane

from deepsight.sim.scenarios.base import I, Scenario, U
from deepsight.sim.scenarios.roads import LANE_WIDTH, LaneMeta, RoadBuilder, Straight

W = LANE_WIDTH


def highway_with_ramp(b: RoadBuilder, x_merge: float, length: float, ramp_len: float, ramp_off: float,
                      speed: float, ramp_speed: float, start: float = -150.0) -> None:
    """A one-way two-lane road along +x (lanes 0 and 1, edges (a, m) then (m, b)) and an
    on-ramp from the right converging into lane 1 at x_merge (edges (r0, r) then (r, m))."""
    b.road(Straight((start, 0.0), (x_merge, 0.0)), fwd=("a", "m"), n_fwd=2, speed_limit=speed,
           shoulder=0.5)
    b.road(Straight((x_merge, 0.0), (x_merge + length, 0.0)), fwd=("m", "b"), n_fwd=2, speed_limit=speed)
    y1 = 1.5 * W  # lane 1 centre
    p_far = np.array([x_merge - ramp_len - 90.0, y1 + ramp_off])
    p_mid = np.array([x_merge - ramp_len, y1 + ramp_off])
    p_end = np.array([x_merge, y1])
    for (a, c), p0, p1 in ((("r0", "r"), p_far, p_mid), (("r", "m"), p_mid, p_end)):
        lane = StraightLane(p0, p1, width=W, line_types=(LineType.NONE, LineType.NONE), speed_limit=ramp_speed)
        b.add_lane(a, c, lane, LaneMeta("driving", False, "solid", "solid", ramp_speed))
        # the ramp's shoulders, so that its edge is not a wall
        d = (p1 - p0) / np.linalg.norm(p1 - p0)
        n = np.array([-d[1], d[0]])
        for off, width, kind in ((W / 2 + 0.75, 1.5, "shoulder"), (-W / 2 - 0.75, 1.5, "shoulder")):
            strip = StraightLane(p0 + n * off, p1 + n * off, width=width, speed_limit=ramp_speed)
            b.strips.append((strip, LaneMeta(kind, False, "none", "none", ramp_speed)))
    # paved gore between the ramp and the highway, so the merge area has no wall
    gore = StraightLane(np.array([x_merge - ramp_len, y1 + ramp_off / 2]), p_end + np.array([0.0, 0.0]),
                        width=ramp_off + W, speed_limit=ramp_speed)
    b.strips.append((gore, LaneMeta("shoulder", False, "none", "none", ramp_speed)))


class MergerIntoSlowTraffic(Scenario):
    """The ego merges from an on-ramp into a lane of slow, dense traffic."""

    name = "MergerIntoSlowTraffic"
    ability = "Merging"
    defaults = {
        "speed_limit": U(12.0, 14.0),
        "ramp_len": U(90.0, 120.0),
        "slow_speed": U(4.0, 6.5),
        "slow_gap": U(14.0, 22.0),  # m between slow vehicles
        "slow_count": I(6, 9),
        "slow_offset": U(-40.0, 0.0),  # where the queue head starts relative to the merge
        "fast_count": I(0, 2),
    }

    def build(self, b: RoadBuilder) -> None:
        p = self.p
        highway_with_ramp(b, 0.0, 130.0, p["ramp_len"], 9.0, p["speed_limit"], p["speed_limit"])
        self.route_lanes = [("r0", "r", 0), ("r", "m", 0), ("m", "b", 1)]
        self.start_s = 20.0
        ramp_total = 90.0 + math.hypot(p["ramp_len"], 9.0)
        self.window = (ramp_total - 60.0, ramp_total + 60.0)

    def populate(self, w) -> None:
        p = self.p
        x = p["slow_offset"] + 60.0  # queue head, metres past the merge on (m, b)
        for _ in range(p["slow_count"]):
            if x >= 0:
                w.add_vehicle(("m", "b", 1), x, p["slow_speed"], route=[("m", "b", 1)], role="slow")
            else:
                lane_len = w.lane(("a", "m", 1)).length
                w.add_vehicle(("a", "m", 1), lane_len + x, p["slow_speed"], route=[("a", "m", 1), ("m", "b", 1)],
                              role="slow")
            x -= p["slow_gap"] + 4.6
        for k in range(p["fast_count"]):
            w.add_vehicle(("a", "m", 0), 30.0 + 45.0 * k, p["speed_limit"], route=[("a", "m", 0), ("m", "b", 0)],
                          role="fast")


class HighwayCutIn(Scenario):
    """A vehicle from an on-ramp forces its way into the ego's lane just ahead of it and
    drives on slower."""

    name = "HighwayCutIn"
    ability = "Merging"
    defaults = {
        "speed_limit": U(14.0, 17.0),
        "ramp_len": U(90.0, 120.0),
        "trigger": U(60.0, 80.0),  # m before the merge point where the ego sets it off
        "lead_m": U(5.0, 10.0),  # where it merges, ahead of the ego's front
        "cut_speed": U(4.5, 7.0),  # its speed once in the lane
        "fast_count": I(0, 2),
    }

    def build(self, b: RoadBuilder) -> None:
        p = self.p
        highway_with_ramp(b, 0.0, 140.0, p["ramp_len"], 9.0, p["speed_limit"], p["speed_limit"])
        self.route_lanes = [("a", "m", 1), ("m", "b", 1)]
        self.start_s = 20.0
        self.window = (110.0, 200.0)
        self.merge_s = 150.0 - self.start_s  # route metres of the merge point (x = 0)
        self.car = None

    def populate(self, w) -> None:
        for k in range(self.p["fast_count"]):
            w.add_vehicle(("a", "m", 0), 10.0 + 50.0 * k, self.p["speed_limit"], route=[("a", "m", 0), ("m", "b", 0)],
                          role="fast")

    def update(self, w) -> None:
        p = self.p
        d_ego = self.merge_s - (w.ego_s + w.ego.LENGTH / 2)  # the ego's front to the merge
        if self.car is None:
            if d_ego > p["trigger"]:
                return
            # appear on the ramp level with the ego, so that at the ego's speed it merges
            # lead_m ahead of it
            ramp = w.lane(("r", "m", 0))
            d_car = d_ego - p["lead_m"] - 2.3
            v = max(w.ego_speed, 6.0)
            if d_car > ramp.length - 1.0 or d_car < 10.0:
                return
            car = w.add_vehicle(("r", "m", 0), ramp.length - d_car, v, target_speed=v,
                                route=[("r", "m", 0), ("m", "b", 1)], role="cut_in")
            car.ignore_limit = True
            car.merged = False
            self.car = car
            return
        car = self.car
        if car not in w.vehicles or car.crashed:
            return
        if car.lane_index[0] == "r":
            # keep level with the ego until the merge (a forced cut-in: it does not yield)
            lane = car.lane
            d_car = lane.length - lane.local_coordinates(car.position)[0]
            t_ego = max(d_ego + p["lead_m"] + car.LENGTH / 2, 1.0) / max(w.ego_speed, 3.0)
            car.target_speed = float(np.clip(d_car / t_ego, 3.0, 22.0))
        elif not car.merged:
            car.merged = True
            car.target_speed = p["cut_speed"]
            car.ignore_limit = False


class EnterActorFlow(Scenario):
    """At a T junction the ego turns right from the minor road into a continuous flow of
    vehicles coming from its left, and must wait for a gap."""

    name = "EnterActorFlow"
    ability = "Merging"
    defaults = {
        "speed_limit": U(10.0, 12.5),
        "approach": U(110.0, 140.0),
        "flow_speed": U(9.5, 12.5),
        "headway": U(1.6, 2.6),  # s between flow vehicles
        "gap_every": I(3, 5),
        "gap": U(9.0, 12.0),  # s, the usable gaps (they shrink on the way: platoons bunch up)
        "opposite": I(0, 3),
        "trigger": U(22.0, 32.0),  # m before the stop line where a flow car is timed at the ego
        "slack": U(-0.4, 0.4),  # s: when it reaches the merge point, relative to the ego
    }

    def build(self, b: RoadBuilder) -> None:
        p = self.p
        # arms: 0 = stem (ego comes from it, heading +y), 1 = east, 2 = west
        j = b.junction((0.0, 0.0), [-math.pi / 2, 0.0, math.pi], arm_length=[p["approach"], 120.0, 110.0])
        self.j = j
        self.route_lanes = [("a0", "j0", 0), ("j0", "x2", 0), ("x2", "b2", 0)]
        self.junction_s = p["approach"] - 0.5 - self.start_s  # route metres of the stop line
        self.window = (self.junction_s - 30.0, self.junction_s + 40.0)

    def populate(self, w) -> None:
        p = self.p
        flow = [("a1", "j1", 0), ("j1", "x2", 0), ("x2", "b2", 0)]
        n = 40
        hw = self.headways(w.rng, n, (p["headway"], p["headway"] + 0.8), p["gap_every"], (p["gap"], p["gap"] + 2.0),
                           self.platoon_time(p["approach"], 125.0, p["flow_speed"]))
        w.add_flow(flow, p["flow_speed"], hw, start=0.0, s0=5.0)
        # some of it already on the road
        for k in range(3):
            w.add_vehicle(("a1", "j1", 0), 50.0 + 25.0 * k, p["flow_speed"], route=flow, role="flow", priority=True)
        other = [("a2", "j2", 0), ("j2", "x1", 0), ("x1", "b1", 0)]
        for k in range(p["opposite"]):
            w.add_vehicle(other[0], 20.0 + 35.0 * k, p["flow_speed"], route=other, role="opposite")
        self.flow = flow
        self.timed = False

    def update(self, w) -> None:
        """Once, as the ego comes up to the junction: a flow car timed to reach the merge
        point when the ego would at its current speed (the test a driver that does not
        look would fail)."""
        if self.timed:
            return
        p = self.p
        d = self.junction_s - (w.ego_s + w.ego.LENGTH / 2)
        if d > p["trigger"]:
            return
        self.timed = True
        if w.ego_speed < 3.0:
            return  # already slowing down for the junction
        arc = 0.5 * math.pi * (self.j.half - 1.75)  # the right turn to the merge point
        t_ego = (d + 0.5 + arc) / w.ego_speed + p["slack"]
        lane = w.lane(self.flow[0])
        to_merge = lane.length + 2 * self.j.half  # from the flow lane's start to the merge point
        # the flow car that can make that time with the least change of speed
        best, need = None, 0.0
        for v in w.vehicles:
            if v.lane_index == self.flow[0]:
                dist = to_merge - lane.local_coordinates(v.position)[0]
                speed = dist / t_ego
                if 0.7 * p["flow_speed"] < speed < 1.35 * p["flow_speed"] and \
                        (best is None or abs(speed - v.speed) < abs(need - best.speed)):
                    best, need = v, speed
        if best is not None:
            best.target_speed, best.ignore_limit, best.info.role = need, True, "timed"
            self.roles["timed"] = best
        else:
            s = to_merge - p["flow_speed"] * t_ego
            if 5.0 < s < lane.length - 5.0:
                w.add_vehicle(self.flow[0], s, p["flow_speed"], route=self.flow, role="timed", priority=True)


class SignalizedJunctionLeftTurn(Scenario):
    """At a signalised cross junction the ego turns left on green across an oncoming flow."""

    name = "SignalizedJunctionLeftTurn"
    ability = "Merging"
    defaults = {
        "speed_limit": U(10.0, 12.5),
        "approach": U(110.0, 140.0),
        "flow_speed": U(8.0, 11.0),
        "headway": U(1.8, 2.6),
        "gap_every": I(3, 5),
        "gap": U(10.0, 13.0),  # s (they shrink on the way: platoons bunch up)
    }

    def build(self, b: RoadBuilder) -> None:
        p = self.p
        # arms: 0 = west (ego, heading +x), 1 = north (-y, the ego's left), 2 = east, 3 = south
        self.j = b.junction((0.0, 0.0), [math.pi, -math.pi / 2, 0.0, math.pi / 2],
                            arm_length=[p["approach"], 110.0, 120.0, 90.0])
        self.route_lanes = [("a0", "j0", 0), ("j0", "x1", 0), ("x1", "b1", 0)]
        self.junction_s = p["approach"] - 0.5 - self.start_s
        self.window = (self.junction_s - 30.0, self.junction_s + 40.0)

    def populate(self, w) -> None:
        p = self.p
        for k, spec in self.j.stop_lines.items():
            w.add_light(spec, "green" if k in (0, 2) else "red")
        flow = [("a2", "j2", 0), ("j2", "x0", 0), ("x0", "b0", 0)]
        hw = self.headways(w.rng, 40, (p["headway"], p["headway"] + 1.0), p["gap_every"], (p["gap"], p["gap"] + 2.0),
                           self.platoon_time(p["approach"], 125.0, p["flow_speed"]))
        w.add_flow(flow, p["flow_speed"], hw, start=0.0, s0=5.0)
        for k in range(3):
            w.add_vehicle(flow[0], 40.0 + 28.0 * k, p["flow_speed"], route=flow, role="flow", priority=True)
