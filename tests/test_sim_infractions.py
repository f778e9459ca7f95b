"""Every infraction type, triggered by a scripted or constant-speed agent, and absent for the
expert on the same route; record format and Bench2Drive scoring."""

from __future__ import annotations

import re

import numpy as np
import pytest

from deepsight.evaluate import drive
from deepsight.geometry import to_ego
from deepsight.metrics.bench2drive import (
    INFRACTION_KEYS,
    PENALTIES,
    SPEED_MSG,
    is_success,
    penalty_factor,
)
from deepsight.sim.agents import ConstantSpeedAgent, ExpertAgent, ScriptedAgent
from deepsight.sim.routes import RouteSpec
from deepsight.sim.scenarios.roads import RouteFrame
from deepsight.sim.state import Control, Trajectory
from deepsight.sim.world import World, WorldConfig

AT = r"at \(x=-?\d+(\.\d+)?, y=-?\d+(\.\d+)?, z=0\.0\)"
FAILING_KEYS = ("collisions_layout", "collisions_pedestrian", "collisions_vehicle", "red_light",
                "stop_infraction", "outside_route_lanes", "yield_emergency_vehicle_infractions",
                "scenario_timeouts", "route_dev", "vehicle_blocked", "route_timeout")


def run(agent, scenario: str, seed: int, cfg: WorldConfig | None = None, max_steps: int | None = None) -> dict:
    return drive(agent, RouteSpec(seed, scenario, seed, seed % 5), World(cfg), max_steps)[0]


def check_record(rec: dict) -> None:
    """Bench2Drive's record layout and the metric module's scoring."""
    assert set(rec) >= {"route_id", "scenario_name", "weather_id", "save_name", "town_name", "status",
                        "num_infractions", "infractions", "scores", "meta"}
    assert re.fullmatch(r"RouteScenario_\d+_rep0", rec["route_id"])
    assert re.fullmatch(r"[A-Za-z]+_1", rec["scenario_name"]) and isinstance(rec["weather_id"], str)
    assert rec["town_name"] == "Embedded" and rec["save_name"].startswith(rec["route_id"] + "_Embedded_")
    assert list(rec["infractions"]) == list(INFRACTION_KEYS)
    assert rec["num_infractions"] == sum(len(v) for v in rec["infractions"].values())
    s = rec["scores"]
    assert 0 <= s["score_route"] <= 100 and 0 <= s["score_penalty"] <= 1
    assert abs(s["score_route"] * s["score_penalty"] - s["score_composed"]) < 1e-3
    pct = 0.0
    if rec["infractions"]["outside_route_lanes"]:
        pct = float(re.search(r"\((\d+(\.\d+)?)% of", rec["infractions"]["outside_route_lanes"][0]).group(1))
    assert abs(penalty_factor(rec["infractions"], pct) - s["score_penalty"]) < 1e-3
    assert all(SPEED_MSG.match(m) for m in rec["infractions"]["min_speed_infractions"])
    assert set(rec["meta"]) >= {"route_length", "duration_game", "duration_system"}


def clean(rec: dict) -> bool:
    return all(not rec["infractions"][k] for k in FAILING_KEYS)


@pytest.mark.parametrize("scenario,seed,key,pattern", [
    ("HardBreakRoute", 1, "collisions_vehicle", r"Agent collided against object with type=vehicle\.[\w.]+ and id=\d+ " + AT),
    ("DynamicObjectCrossing", 1, "collisions_pedestrian", r"Agent collided against object with type=walker\.pedestrian\.\d+ and id=\d+ " + AT),
    ("ConstructionObstacle", 1, "collisions_layout", r"Agent collided against object with type=static\.prop\.\w+ and id=\d+ " + AT),
    ("VanillaSignalizedTurnEncounterRedLight", 1, "red_light", r"Agent ran a red light \d+ " + AT),
    ("VanillaNonSignalizedTurnEncounterStopsign", 2, "stop_infraction", r"Agent ran a stop with id=\d+ " + AT),
    ("YieldToEmergencyVehicle", 1, "yield_emergency_vehicle_infractions", r"Agent failed to yield to an emergency vehicle"),
])
def test_constant_speed_commits_it_and_the_expert_does_not(scenario: str, seed: int, key: str, pattern: str) -> None:
    rec = run(ConstantSpeedAgent(), scenario, seed)
    check_record(rec)
    assert rec["infractions"][key], rec["infractions"]
    assert all(re.fullmatch(pattern, m) for m in rec["infractions"][key]), rec["infractions"][key]
    assert not is_success(rec)
    if key in PENALTIES:
        assert rec["scores"]["score_penalty"] <= PENALTIES[key] + 1e-9
    expert = run(ExpertAgent(), scenario, seed)
    check_record(expert)
    assert expert["status"] == "Completed" and clean(expert), expert["infractions"]
    assert is_success(expert) and expert["scores"]["score_composed"] == 100.0


def test_road_edge_is_a_layout_collision() -> None:
    rec = run(ScriptedAgent(lambda obs, k: Control(throttle=0.5, steer=0.6)), "HardBreakRoute", 1, max_steps=80)
    msgs = rec["infractions"]["collisions_layout"]
    assert msgs and re.fullmatch(r"Agent collided against object with type=static\.guardrail and id=0 " + AT, msgs[0])
    assert len(msgs) == 1  # pressed against the same edge: counted once


def _offset_follower(offset: float, speed: float = 7.0):
    """A trajectory agent that drives the route at a lateral offset (negative: left)."""
    frame = {}

    def policy(obs, k):
        if "fr" not in frame:
            frame["fr"] = RouteFrame(policy.geometry.route)
        fr = frame["fr"]
        s = float(fr.project(np.array([obs.ego.x, obs.ego.y]))[0][0])
        ahead = s + speed * 0.5 * np.arange(1, 5)
        pts = fr.poses(ahead, np.full(4, offset))
        return Trajectory(to_ego(pts, obs.ego.x, obs.ego.y, obs.ego.yaw))

    agent = ScriptedAgent(policy)
    base_reset = agent.reset

    def reset(route, geometry):
        base_reset(route, geometry)
        policy.geometry = geometry
        frame.clear()

    agent.reset = reset
    return agent


def test_outside_route_lanes_scales_the_penalty() -> None:
    cfg = WorldConfig(scenario_params={"DynamicObjectCrossing": {"oncoming": 0}})
    rec = run(_offset_follower(-3.5), "DynamicObjectCrossing", 3, cfg, max_steps=140)
    msgs = rec["infractions"]["outside_route_lanes"]
    assert len(msgs) == 1
    m = re.fullmatch(r"Agent went outside its route lanes for about (\d+(\.\d+)?) meters "
                     r"\((\d+(\.\d+)?)% of the completed route\)", msgs[0])
    assert m, msgs
    pct = float(m.group(3))
    assert 50.0 < pct <= 100.0  # most of what it drove was in the opposite lane
    assert abs(rec["scores"]["score_penalty"] - (1 - pct / 100)) < 1e-3
    # a same-direction neighbour lane is fine
    cfg = WorldConfig(scenario_params={"ParkedObstacle": {"left_traffic": 0}})
    rec = run(_offset_follower(-3.5), "ParkedObstacle", 3, cfg, max_steps=100)
    assert not rec["infractions"]["outside_route_lanes"]


def test_blocked_ends_the_route() -> None:
    rec = run(ScriptedAgent(lambda obs, k: Control(brake=1.0)), "HardBreakRoute", 1)
    assert rec["status"] == "Failed - Agent got blocked"
    assert re.fullmatch(r"Agent got blocked " + AT, rec["infractions"]["vehicle_blocked"][0])
    assert abs(rec["meta"]["duration_game"] - 60.0) < 0.11
    check_record(rec)


def test_route_timeout_ends_the_route() -> None:
    rec = run(ConstantSpeedAgent(speed=1.0), "ParkedObstacle", 1, WorldConfig(route_timeout_s=8.0))
    assert rec["status"] == "Failed - Agent timed out" and rec["infractions"]["route_timeout"] == ["Route timeout."]
    assert 0 < rec["scores"]["score_route"] < 10


def test_scenario_timeout() -> None:
    cfg = WorldConfig(scenario_timeout_s=10.0, blocked_s=20.0)
    rec = run(ConstantSpeedAgent(), "ParkedObstacleTwoWays", 2, cfg)
    assert rec["infractions"]["scenario_timeouts"] == ["Agent timed out a scenario"]
    assert rec["status"] == "Failed - Agent got blocked"
    expert = run(ExpertAgent(), "ParkedObstacleTwoWays", 2)  # waits for a gap well within the default 60 s
    assert clean(expert), expert["infractions"]


def test_route_deviation_ends_the_route() -> None:
    # straight on through the junction where the route turns left
    rec = run(ScriptedAgent(lambda obs, k: Control(throttle=0.35, steer=0.0)), "SignalizedJunctionLeftTurn", 1)
    assert rec["status"] == "Failed - Agent deviated from the route"
    assert re.fullmatch(r"Agent deviated from the route " + AT, rec["infractions"]["route_dev"][0])


def test_efficiency_messages_and_traffic_signs_meta() -> None:
    rec = run(ExpertAgent(), "VanillaNonSignalizedTurnEncounterStopsign", 4)
    msgs = rec["infractions"]["min_speed_infractions"]
    assert 18 <= len(msgs) <= 21  # one per 1/20 of the route
    x = [float(SPEED_MSG.match(m).group(1)) for m in msgs]
    assert 10.0 < np.mean(x) < 300.0
    frac = rec["meta"]["junction_fraction"]
    assert 0.2 < frac < 0.95  # the stop line + 8 m, as a route fraction
    assert "junction_fraction" not in run(ExpertAgent(), "HardBreakRoute", 2)["meta"]


def test_perfect_needs_no_message_at_all() -> None:
    w = World()
    rec, _, _ = drive(ExpertAgent(), RouteSpec(1, "HardBreakRoute", 1, 0), w)
    assert rec["status"] == "Completed" and rec["num_infractions"] > 0  # efficiency messages
    for v in w.monitor.events.values():
        v.clear()
    assert w.record()["status"] == "Perfect"
