"""Emergency Brake: something appears in the ego's path and it must brake in time."""

from __future__ import annotations

import math

import numpy as np

from deepsight.sim.scenarios.base import I, Scenario, U
from deepsight.sim.scenarios.roads import LANE_WIDTH, SHOULDER, RoadBuilder, Straight
from deepsight.sim.state import TRUCK

W_HALF = LANE_WIDTH / 2


def _oncoming(w, lane, n: int, speed: float, spacing: tuple[float, float]) -> None:
    """Background vehicles on an opposite-direction lane, evenly spread with jitter."""
    s = float(w.rng.uniform(10, 30))
    length = w.lane(lane).length
    for _ in range(n):
        if s > length - 20:
            break
        w.add_vehicle(lane, s, speed, role="oncoming")
        s += float(w.rng.uniform(*spacing))


class HardBreakRoute(Scenario):
    """A lead vehicle brakes hard to a standstill, waits, and drives on."""

    name = "HardBreakRoute"
    ability = "Emergency_Brake"
    defaults = {
        "length": U(230.0, 280.0),
        "lead_gap": U(18.0, 28.0),  # m ahead of the ego at the start
        "lead_speed": U(9.0, 12.0),
        "brake_at": U(90.0, 140.0),  # route metres where the lead brakes
        "brake_decel": U(6.0, 8.0),
        "hold": U(2.0, 4.0),  # s standing before it drives on
        "oncoming": I(0, 4),
    }

    def build(self, b: RoadBuilder) -> None:
        L = self.p["length"]
        b.road(Straight((0.0, 0.0), (L, 0.0)), fwd=("a", "b"), bwd=("b", "a"), n_fwd=1, n_bwd=1)
        self.route_lanes = [("a", "b", 0)]
        s = self.p["brake_at"]
        self.window = (s - 40.0, s + 40.0)

    def populate(self, w) -> None:
        p = self.p
        lead = w.add_vehicle(("a", "b", 0), self.start_s + p["lead_gap"], 0.0, target_speed=p["lead_speed"],
                             role="lead")
        lead.state_t = None
        _oncoming(w, ("b", "a", 0), p["oncoming"], p["speed_limit"], (35.0, 60.0))

    def update(self, w) -> None:
        lead = self.roles["lead"]
        if lead not in w.vehicles:
            return
        p = self.p
        s_lead = w.frame_route.project(lead.position)[0][0]
        if lead.state_t is None and s_lead >= p["brake_at"]:
            lead.state_t = w.t
            lead.forced_accel = -p["brake_decel"]
        elif lead.state_t is not None and lead.forced_accel is not None:
            if lead.speed <= 0.01 and lead.forced_accel < 0:
                lead.forced_accel = 0.0  # standing
                lead.hold_from = w.t
            elif lead.forced_accel == 0.0 and w.t - lead.hold_from >= p["hold"]:
                lead.forced_accel = None  # IDM again


def _timed_walk(w, walker, cross_r: float, ego_front_s: float, walker_s: float, slack: float) -> bool:
    """Start `walker` when, at the ego's current speed, the ego would reach the walker's
    line about when the walker reaches the ego's lane centre (+ slack seconds)."""
    v = max(w.ego_speed, 1.0)
    t_ego = (walker_s - ego_front_s) / v
    t_walk = abs(cross_r) / walker.walk_speed
    if t_ego <= t_walk + slack:
        walker.start()
        return True
    return False


class DynamicObjectCrossing(Scenario):
    """A pedestrian steps out from behind a parked van onto the road in front of the ego."""

    name = "DynamicObjectCrossing"
    ability = "Emergency_Brake"
    defaults = {
        "speed_limit": U(9.0, 11.5),
        "length": U(220.0, 270.0),
        "cross_at": U(90.0, 140.0),
        "walk_speed": U(1.4, 2.2),
        "slack": U(0.3, 0.9),
        "oncoming": I(0, 3),
    }

    def build(self, b: RoadBuilder) -> None:
        b.road(Straight((0.0, 0.0), (self.p["length"], 0.0)), fwd=("a", "b"), bwd=("b", "a"), n_fwd=1, n_bwd=1)
        self.route_lanes = [("a", "b", 0)]
        s = self.p["cross_at"]
        self.window = (s - 40.0, s + 30.0)

    def populate(self, w) -> None:
        p = self.p
        lane = w.lane(("a", "b", 0))
        s = self.start_s + p["cross_at"]
        h = lane.heading_at(s)
        # the occluder stands on the shoulder, clear of the lane
        w.add_static(TRUCK, lane.position(s - 5.5, W_HALF + SHOULDER / 2 + 0.6), h, role="occluder")
        start = lane.position(s, W_HALF + SHOULDER + 0.8)
        end = lane.position(s, -(W_HALF + LANE_WIDTH + SHOULDER + 1.0))
        self.walker = w.add_walker(np.array([start, end]), p["walk_speed"], role="walker")
        self.walker.cross_r = W_HALF + SHOULDER + 0.8
        self.walker_s = p["cross_at"]
        _oncoming(w, ("b", "a", 0), p["oncoming"], p["speed_limit"], (40.0, 70.0))

    def update(self, w) -> None:
        if not self.walker.walking:
            _timed_walk(w, self.walker, self.walker.cross_r, w.ego_s + w.ego.LENGTH / 2, self.walker_s,
                        self.p["slack"])


class PedestrianCrossing(Scenario):
    """Pedestrians cross the road just after a junction as the ego drives straight through."""

    name = "PedestrianCrossing"
    ability = "Emergency_Brake"
    defaults = {
        "speed_limit": U(9.0, 11.5),
        "approach": U(110.0, 140.0),
        "walkers": I(1, 3),
        "walk_speed": U(1.2, 1.8),
        "slack": U(0.2, 1.0),
    }

    def build(self, b: RoadBuilder) -> None:
        p = self.p
        # arms: 0 = west (ego, heading +x), 1 = north, 2 = east (exit), 3 = south
        self.j = b.junction((0.0, 0.0), [math.pi, -math.pi / 2, 0.0, math.pi / 2],
                            arm_length=[p["approach"], 80.0, 110.0, 80.0])
        self.route_lanes = [("a0", "j0", 0), ("j0", "x2", 0), ("x2", "b2", 0)]
        self.junction_s = p["approach"] - 0.5 - self.start_s
        self.window = (self.junction_s - 30.0, self.junction_s + 45.0)

    def populate(self, w) -> None:
        p = self.p
        half = self.j.half
        x = half + 3.0  # the crossing, just past the junction box on the exit arm
        self.cross_s = self.junction_s + 0.5 + 2 * half + 3.0
        self.walkers = []
        for k in range(p["walkers"]):
            y0 = W_HALF + LANE_WIDTH / 2 + SHOULDER + 1.0 + 0.8 * k  # on the right sidewalk (ego's right: +y)
            start = np.array([x + 0.9 * k, y0])
            end = np.array([x + 0.9 * k, -(LANE_WIDTH + SHOULDER + 1.5)])
            wk = w.add_walker(np.array([start, end]), p["walk_speed"] * (1.0 - 0.08 * k), role=f"walker{k}")
            wk.cross_r = y0 - LANE_WIDTH / 2
            self.walkers.append(wk)
        # a couple of vehicles the other way, straight through (no conflict)
        other = [("a2", "j2", 0), ("j2", "x0", 0), ("x0", "b0", 0)]
        for k in range(int(w.rng.integers(0, 3))):
            w.add_vehicle(other[0], 20.0 + 40.0 * k, p["speed_limit"], route=other, role="oncoming")

    def update(self, w) -> None:
        lead = self.walkers[0]
        if not lead.walking and _timed_walk(w, lead, lead.cross_r, w.ego_s + w.ego.LENGTH / 2, self.cross_s,
                                            self.p["slack"]):
            for wk in self.walkers[1:]:
                wk.start()


class StaticCutIn(Scenario):
    """A vehicle from a queue standing in the right lane pulls out into the ego's lane."""

    name = "StaticCutIn"
    ability = "Emergency_Brake"
    defaults = {
        "length": U(230.0, 280.0),
        "queue_at": U(70.0, 110.0),  # route metres of the queue's last car
        "queue": I(4, 6),
        "cut_index": I(1, 3),  # which car (from the back) cuts in
        "trigger": U(14.0, 22.0),  # m from the ego's front to its rear when it goes
        "cut_speed": U(6.0, 8.0),
    }

    def build(self, b: RoadBuilder) -> None:
        b.road(Straight((0.0, 0.0), (self.p["length"], 0.0)), fwd=("a", "b"), bwd=("b", "a"), n_fwd=2, n_bwd=1)
        self.route_lanes = [("a", "b", 0)]
        s = self.p["queue_at"]
        self.window = (s - 40.0, s + 60.0)

    def populate(self, w) -> None:
        p = self.p
        s = self.start_s + p["queue_at"]
        self.queue = []
        for k in range(p["queue"]):
            car = w.add_vehicle(("a", "b", 1), s + k * 7.5, 0.0, target_speed=0.0, role=f"queue{k}")
            car.forced_accel = -3.0  # standing in the jam
            self.queue.append(car)
        w.add_static(TRUCK, w.lane(("a", "b", 1)).position(s + p["queue"] * 7.5 + 2.0, 0.3), 0.0,
                     role="jam_head")
        self.cutter = self.queue[p["cut_index"]]
        self.cut = False

    def update(self, w) -> None:
        if self.cut:
            return
        c = self.cutter
        gap = (c.position[0] - c.LENGTH / 2) - (w.ego.position[0] + w.ego.LENGTH / 2)
        if gap <= self.p["trigger"]:
            self.cut = True
            c.forced_accel = None
            c.cutting_in = True
            c.target_lane_index = ("a", "b", 0)
            c.route = [("a", "b", 0)]
            c.target_speed = self.p["cut_speed"]
