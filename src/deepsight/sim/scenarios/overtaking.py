"""Overtaking: a static obstacle blocks the ego's lane and it must drive around it, through
a same-direction lane with traffic from behind, or (TwoWays) the opposite lane between
oncoming vehicles."""

from __future__ import annotations

import math

from deepsight.sim.scenarios.base import I, Scenario, U
from deepsight.sim.scenarios.roads import LANE_WIDTH, RoadBuilder, Straight
from deepsight.sim.state import BARRIER, CAR, CONE, EMERGENCY

W = LANE_WIDTH
BACK = 100.0  # m of road behind the ego's start (traffic from behind starts there)


class _TwoLanes(Scenario):
    """Two same-direction lanes (ego in the right one, lane 1) and one opposite lane."""

    defaults = {
        "length": U(230.0, 280.0),
        "obstacle_at": U(90.0, 130.0),  # route metres
        "left_traffic": I(1, 3),
        "left_speed": U(9.0, 12.0),
    }

    def build(self, b: RoadBuilder) -> None:
        b.road(Straight((-BACK, 0.0), (self.p["length"], 0.0)), fwd=("a", "b"), bwd=("b", "a"), n_fwd=2, n_bwd=1)
        self.route_lanes = [("a", "b", 1)]
        self.start_s = BACK + 5.0
        s = self.p["obstacle_at"]
        self.window = (s - 40.0, s + 40.0)

    def lane_s(self, route_s: float) -> float:
        return self.start_s + route_s

    def populate(self, w) -> None:
        p = self.p
        # the left lane: vehicles from behind (a gap must be found) and ahead
        s = float(w.rng.uniform(15.0, 40.0))
        for _ in range(p["left_traffic"]):
            w.add_vehicle(("a", "b", 0), s, p["left_speed"], role="left")
            s += float(w.rng.uniform(35.0, 60.0))
        for k in range(int(w.rng.integers(0, 3))):
            w.add_vehicle(("b", "a", 0), 40.0 + 60.0 * k, p["speed_limit"], role="oncoming")
        self.place(w)

    def place(self, w) -> None:
        raise NotImplementedError


class ParkedObstacle(_TwoLanes):
    """A vehicle parked half in the ego's lane; the left lane has traffic."""

    name = "ParkedObstacle"
    ability = "Overtaking"
    defaults = {**_TwoLanes.defaults, "lateral": U(0.3, 0.9)}

    def place(self, w) -> None:
        lane = w.lane(("a", "b", 1))
        s = self.lane_s(self.p["obstacle_at"])
        w.add_static(CAR, lane.position(s, self.p["lateral"]), lane.heading_at(s), role="parked")


class ConstructionObstacle(_TwoLanes):
    """A construction zone (warning sign, cones tapering across the lane) closes the
    ego's lane; the left lane has traffic."""

    name = "ConstructionObstacle"
    ability = "Overtaking"
    defaults = {**_TwoLanes.defaults, "zone": U(12.0, 22.0)}

    def place(self, w) -> None:
        lane = w.lane(("a", "b", 1))
        s0 = self.lane_s(self.p["obstacle_at"])
        h = lane.heading_at(s0)
        w.add_static(BARRIER, lane.position(s0, 0.0), h + math.pi / 2, role="warning")
        taper = [(s0 + 2.0 + 2.5 * k, 1.6 - 1.0 * k) for k in range(4)]  # from the edge across the lane
        run = [(s0 + 12.0 + 3.0 * k, -1.4) for k in range(int(self.p["zone"] // 3))]
        back = [(run[-1][0] + 3.0 + 2.5 * k, -0.6 + 0.9 * k) for k in range(3)]
        for s, r in taper + run + back:
            w.add_static(CONE, lane.position(s, r), h, role="cone", solid=False)


class _TwoWays(Scenario):
    """One lane each way; the obstacle in the ego's lane must be passed through the
    opposite lane, between the vehicles of an oncoming flow (Bench2Drive switches its
    wrong-lane test off around the obstacle; so does `wrong_lane_ok`)."""

    defaults = {
        "length": U(220.0, 270.0),
        "obstacle_at": U(90.0, 130.0),
        "flow_speed": U(8.0, 11.0),
        "headway": U(2.5, 4.0),
        "gap_every": I(2, 4),
        "gap": U(15.0, 19.0),  # s: enough to pass from a standstill behind the obstacle
    }

    def build(self, b: RoadBuilder) -> None:
        b.road(Straight((-60.0, 0.0), (self.p["length"], 0.0)), fwd=("a", "b"), bwd=("b", "a"), n_fwd=1, n_bwd=1)
        self.route_lanes = [("a", "b", 0)]
        self.start_s = 65.0
        s = self.p["obstacle_at"]
        self.window = (s - 40.0, s + self.extent + 30.0)
        # from the approach until the ego is back in its lane past the obstacle
        self.wrong_lane_ok = [(s - 40.0, s + self.extent + 40.0)]

    def lane_s(self, route_s: float) -> float:
        return self.start_s + route_s

    def populate(self, w) -> None:
        p = self.p
        hw = self.headways(w.rng, 30, (p["headway"], p["headway"] + 1.5), p["gap_every"], (p["gap"], p["gap"] + 3.0))
        w.add_flow([("b", "a", 0)], p["flow_speed"], hw, start=0.0, s0=5.0, role="oncoming", priority=False)
        lane = w.lane(("b", "a", 0))
        s = float(w.rng.uniform(40.0, 70.0))
        while s < lane.length - 80.0:
            w.add_vehicle(("b", "a", 0), s, p["flow_speed"], role="oncoming")
            s += float(w.rng.uniform(30.0, 45.0))
        self.place(w)

    def place(self, w) -> None:
        raise NotImplementedError


class ParkedObstacleTwoWays(_TwoWays):
    """A vehicle parked half in the ego's lane of a two-way road with oncoming traffic."""

    name = "ParkedObstacleTwoWays"
    ability = "Overtaking"
    defaults = {**_TwoWays.defaults, "lateral": U(0.2, 0.7)}
    extent = 2.5  # m the obstacle reaches past obstacle_at

    def place(self, w) -> None:
        lane = w.lane(("a", "b", 0))
        s = self.lane_s(self.p["obstacle_at"])
        w.add_static(CAR, lane.position(s, self.p["lateral"]), lane.heading_at(s), role="parked")


class AccidentTwoWays(_TwoWays):
    """Two crashed cars across the ego's lane with a police car behind them, lights on."""

    name = "AccidentTwoWays"
    ability = "Overtaking"
    defaults = {**_TwoWays.defaults, "spread": U(5.5, 8.0)}
    extent = 19.0

    def place(self, w) -> None:
        lane = w.lane(("a", "b", 0))
        s = self.lane_s(self.p["obstacle_at"])
        h = lane.heading_at(s)
        w.add_static(EMERGENCY, lane.position(s, 0.3), h, role="police", type_id="vehicle.dodge.charger_police_2020",
                     siren=True)
        a1 = float(w.rng.uniform(0.15, 0.35))
        w.add_static(CAR, lane.position(s + 8.0, 0.1), h + a1, role="crashed")
        w.add_static(CAR, lane.position(s + 8.0 + self.p["spread"], 0.4), h - a1 * 0.7, role="crashed2")
