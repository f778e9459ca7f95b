"""Traffic Signs: lights and stop signs at junctions, with crossing traffic that has the
right of way while the ego must wait."""

from __future__ import annotations

import math

from deepsight.sim.scenarios.base import C, I, Scenario, U
from deepsight.sim.scenarios.roads import RoadBuilder

# arms of the cross junction: 0 = west (the ego, heading +x), 1 = north (-y, the ego's
# left), 2 = east, 3 = south (+y, the ego's right)
ARMS = [math.pi, -math.pi / 2, 0.0, math.pi / 2]
EXIT = {"left": 1, "right": 3, "straight": 2}


class _Junction(Scenario):
    defaults = {
        "speed_limit": U(10.0, 12.5),
        "approach": U(110.0, 140.0),
        "turn": C("left", "right"),
        "cross_speed": U(8.0, 11.0),
        "headway": U(2.5, 4.0),
        "gap_every": I(2, 3),
        "gap": U(8.0, 11.0),
    }

    def build(self, b: RoadBuilder) -> None:
        p = self.p
        self.j = b.junction((0.0, 0.0), ARMS, arm_length=[p["approach"], 100.0, 100.0, 100.0])
        out = EXIT[p["turn"]]
        self.route_lanes = [("a0", "j0", 0), ("j0", f"x{out}", 0), (f"x{out}", f"b{out}", 0)]
        self.junction_s = p["approach"] - 0.5 - self.start_s  # route metres of the stop line
        self.window = (self.junction_s - 30.0, self.junction_s + 40.0)

    def cross_flows(self, w, start: float = 0.0) -> None:
        """Straight-through traffic on the crossing road, both directions, with their gaps
        arriving together (a turn crosses both: usable gaps must be common to them)."""
        p = self.p
        hw = self.headways(w.rng, 30, (p["headway"], p["headway"] + 1.5), p["gap_every"], (p["gap"], p["gap"] + 3))
        for src, dst in ((1, 3), (3, 1)):
            route = [(f"a{src}", f"j{src}", 0), (f"j{src}", f"x{dst}", 0), (f"x{dst}", f"b{dst}", 0)]
            w.add_flow(route, p["cross_speed"], list(hw), start=start + float(w.rng.uniform(0.0, 1.0)), s0=5.0,
                       role="cross")


class VanillaSignalizedTurnEncounterRedLight(_Junction):
    """The ego's light turns yellow, then red as it approaches; it must stop at the line,
    wait while the crossing road has green, and turn when its light is green again."""

    name = "VanillaSignalizedTurnEncounterRedLight"
    ability = "Traffic_Signs"
    defaults = {
        **_Junction.defaults,
        "trigger_s": U(3.5, 5.0),  # s before the ego would reach the line at the limit
        "yellow": 3.0,
        "red": U(10.0, 16.0),  # s the crossing road has green
    }

    def populate(self, w) -> None:
        self.lights = {k: w.add_light(spec, "green" if k in (0, 2) else "red") for k, spec in self.j.stop_lines.items()}
        self.triggered = False
        self.cross_flows(w, start=2.0)

    def update(self, w) -> None:
        if self.triggered:
            return
        p = self.p
        dist = self.junction_s - (w.ego_s + w.ego.LENGTH / 2)
        if dist <= p["trigger_s"] * p["speed_limit"]:
            self.triggered = True
            mine = {self.lights[0]: None, self.lights[2]: None}
            cross = {self.lights[1]: None, self.lights[3]: None}

            def states(a: str, b: str) -> dict[int, str]:
                return {**{k: a for k in mine}, **{k: b for k in cross}}

            w.schedule_lights(w.t, [(p["yellow"], states("yellow", "red")), (1.0, states("red", "red")),
                                     (p["red"], states("red", "green")), (p["yellow"], states("red", "yellow")),
                                     (1.0, states("red", "red")), (0.0, states("green", "red"))])


class VanillaNonSignalizedTurnEncounterStopsign(_Junction):
    """A stop sign on the ego's approach: stop at the line, yield to the crossing road's
    traffic, then turn."""

    name = "VanillaNonSignalizedTurnEncounterStopsign"
    ability = "Traffic_Signs"

    def populate(self, w) -> None:
        w.add_stop_sign(self.j.stop_lines[0])
        w.add_stop_sign(self.j.stop_lines[2])
        self.cross_flows(w)
