"""Give Way: the ego must make room for others (an emergency vehicle, invading traffic)."""

from __future__ import annotations

import math

from deepsight.sim.scenarios.base import C, I, Scenario, U
from deepsight.sim.scenarios.roads import LANE_WIDTH, Arc, RoadBuilder, Straight
from deepsight.sim.state import EMERGENCY, EMERGENCY_TYPES

W = LANE_WIDTH


class YieldToEmergencyVehicle(Scenario):
    """An emergency vehicle with its siren on comes up from behind in the ego's lane; the
    ego must move to the other lane and let it pass (Bench2Drive fails the route when
    the vehicle is still behind the ego at the end of the scenario)."""

    name = "YieldToEmergencyVehicle"
    ability = "Give_Way"
    defaults = {
        "length": U(260.0, 320.0),
        "ego_lane": C(0, 1),
        "ev_behind": U(45.0, 70.0),  # m behind the ego when it appears
        "ev_at": U(2.0, 6.0),  # s after the start
        "ev_speed": U(16.0, 19.0),
        "ev_type": C("ambulance", "firetruck", "police"),
        "other_traffic": I(0, 2),
    }

    def build(self, b: RoadBuilder) -> None:
        b.road(Straight((-150.0, 0.0), (self.p["length"], 0.0)), fwd=("a", "b"), bwd=("b", "a"), n_fwd=2, n_bwd=1)
        self.route_lanes = [("a", "b", int(self.p["ego_lane"]))]
        self.start_s = 155.0
        self.window = (0.0, self.p["length"] - 60.0)

    def populate(self, w) -> None:
        p = self.p
        other = 1 - int(p["ego_lane"])
        s = float(w.rng.uniform(60.0, 110.0)) + self.start_s
        for _ in range(p["other_traffic"]):
            w.add_vehicle(("a", "b", other), s, p["speed_limit"] * 0.8, role="other")
            s += float(w.rng.uniform(45.0, 70.0))

    def update(self, w) -> None:
        if self.ev is None and w.t >= self.p["ev_at"]:
            lane = ("a", "b", int(self.p["ego_lane"]))
            s_ego = w.lane(lane).local_coordinates(w.ego.position)[0]
            ev = w.add_vehicle(lane, max(5.0, s_ego - self.p["ev_behind"]), self.p["ev_speed"] * 0.8,
                               target_speed=self.p["ev_speed"], kind=EMERGENCY, role="ev", siren=True,
                               type_id=EMERGENCY_TYPES[self.p["ev_type"]])
            ev.ignore_limit = True
            self.ev = ev


class InvadingTurn(Scenario):
    """In a long curve, oncoming vehicles cut across the centre line into the ego's lane;
    the ego must keep to the right edge of its lane (onto the shoulder) to avoid them."""

    name = "InvadingTurn"
    ability = "Give_Way"
    defaults = {
        "radius": U(60.0, 90.0),
        "angle": U(70.0, 100.0),  # degrees of curve
        "direction": C(1, -1),  # 1: right-hand curve, -1: left-hand
        "invade": U(2.0, 2.4),  # m their centre sits left of their lane's centre (over the centre line)
        "invaders": I(2, 4),
        "invader_speed": U(6.0, 8.5),
        "spacing": U(25.0, 40.0),
        "meet_at": U(70.0, 110.0),  # route metres where the first one should meet the ego
    }

    def build(self, b: RoadBuilder) -> None:
        p = self.p
        L0, L1 = 60.0, 90.0
        R, th = p["radius"], math.radians(p["angle"])
        cw = p["direction"] == 1
        b.road(Straight((0.0, 0.0), (L0, 0.0)), fwd=("a", "c"), bwd=("c", "a"), n_fwd=1, n_bwd=1)
        # the curve's centre is to the right (+y) for a right-hand curve
        cy = R if cw else -R
        phase0 = -math.pi / 2 if cw else math.pi / 2
        phase1 = phase0 + th if cw else phase0 - th
        b.road(Arc((L0, cy), R, phase0, phase1, cw), fwd=("c", "d"), bwd=("d", "c"), n_fwd=1, n_bwd=1)
        end = Arc((L0, cy), R, phase0, phase1, cw).point(R * th)
        h = phase1 + (math.pi / 2 if cw else -math.pi / 2)
        far = (end[0] + L1 * math.cos(h), end[1] + L1 * math.sin(h))
        b.road(Straight(tuple(end), far), fwd=("d", "e"), bwd=("e", "d"), n_fwd=1, n_bwd=1)
        self.route_lanes = [("a", "c", 0), ("c", "d", 0), ("d", "e", 0)]
        self.window = (p["meet_at"] - 40.0, p["meet_at"] + 60.0)

    def populate(self, w) -> None:
        p = self.p
        # place them so that the first reaches the meeting point when the ego (at about
        # the speed limit after its start) does; they drive the opposite lanes with an offset
        t_meet = p["meet_at"] / max(0.75 * p["speed_limit"], 1.0) + 2.5
        route = [("e", "d", 0), ("d", "c", 0), ("c", "a", 0)]
        lanes = [w.lane(k) for k in route]
        total = sum(ln.length for ln in lanes)
        meet_lane_s = total - (p["meet_at"] + self.start_s)  # along the opposite lanes
        for k in range(p["invaders"]):
            s = meet_lane_s - p["invader_speed"] * t_meet - k * p["spacing"]
            if s < 0 or s > total - 10:
                continue
            i = 0
            while i < len(lanes) - 1 and s > lanes[i].length:
                s -= lanes[i].length
                i += 1
            w.add_vehicle(route[i], s, p["invader_speed"], route=route[i:], role="invader", lateral=-p["invade"])
