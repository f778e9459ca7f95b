"""The world wrapper: determinism, observations, control limits, sensors hook, records."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from deepsight.config import from_dict
from deepsight.evaluate import drive
from deepsight.metrics.comfort import load_metric_info, route_comfort
from deepsight.sim.agents import ConstantSpeedAgent, ExpertAgent, ScriptedAgent
from deepsight.sim.routes import RouteSpec
from deepsight.sim.scenarios import SCENARIOS
from deepsight.sim.scenarios.base import ScenarioError
from deepsight.sim.state import CONE, EMERGENCY, WALKER, Control, Observation
from deepsight.sim.world import World, WorldConfig

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "data_format.md"
CUES = ("emergency_vehicle", "construction_zone", "parked_obstacle", "blocked_lane", "oncoming_traffic",
        "stop_sign", "red_light", "yellow_light", "green_light", "walker_crossing", "lead_vehicle_braking",
        "cut_in", "merging_traffic", "junction")


def _trace(route: RouteSpec, steps: int) -> tuple[list[np.ndarray], dict]:
    w = World()
    agent = ExpertAgent()
    obs = w.reset(route)
    agent.reset(route, w.geometry)
    states = []
    for _ in range(steps):
        if w.done:
            break
        obs = w.step(agent.act(obs))
        snap = obs.snapshot
        states.append(np.array([[a.id, a.x, a.y, a.yaw, a.speed] for a in [snap.ego, *snap.actors]]))
    w.finish()
    return states, w.record()


def test_same_seed_same_run_bit_for_bit() -> None:
    route = RouteSpec(3, "StaticCutIn", 17, 2)
    a, rec_a = _trace(route, 120)
    b, rec_b = _trace(route, 120)
    assert len(a) == len(b) == 120
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    # the wall-clock duration is the only field allowed to differ
    rec_a["meta"].pop("duration_system")
    rec_b["meta"].pop("duration_system")
    assert json.dumps(rec_a, sort_keys=True) == json.dumps(rec_b, sort_keys=True)
    c, _ = _trace(RouteSpec(3, "StaticCutIn", 18, 2), 120)
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=False))  # another seed differs


def test_every_scenario_builds_and_observes() -> None:
    for name in sorted(SCENARIOS):
        w = World()
        obs = w.reset(RouteSpec(1, name, 5, 1))
        g = w.geometry
        assert isinstance(obs, Observation) and obs.frame == 0
        assert g.route.shape[1] == 2 and 120.0 < w.frame_route.length < 420.0, name
        assert len(g.route_speed_limit) == len(g.route) == len(g.route_command)
        assert any(ln.on_route for ln in g.lanes) and any(ln.kind == "sidewalk" for ln in g.lanes)
        assert obs.route.command_near in (1, 2, 3, 4) and 0.0 <= obs.route.completion <= 1.0
        assert obs.scene_labels["scenario"] == name
        assert set(obs.scene_labels["cues"]) <= set(CUES)
        ids = [a.id for a in obs.snapshot.actors] + [obs.ego.id]
        assert len(set(ids)) == len(ids), name
        for a in obs.snapshot.actors:
            assert a.type_id and a.kind
            assert all(0 <= c <= 255 for c in a.color)
        obs = w.step(Control(throttle=0.5))
        assert obs.frame == 1 and math.isclose(obs.t, 0.1)


def test_cue_names_are_the_documented_ones() -> None:
    text = DOC.read_text()
    assert all(f"`{c}`" in text for c in CUES)


def test_world_objects_have_kinds() -> None:
    kinds = {}
    for name in ("ConstructionObstacle", "AccidentTwoWays", "DynamicObjectCrossing",
                 "VanillaSignalizedTurnEncounterRedLight", "VanillaNonSignalizedTurnEncounterStopsign"):
        w = World()
        obs = w.reset(RouteSpec(1, name, 2, 0))
        kinds[name] = {a.kind for a in obs.snapshot.actors}
        if name == "VanillaSignalizedTurnEncounterRedLight":
            mine = [a for a in obs.snapshot.actors if a.kind == "traffic_light" and a.affects_ego]
            assert len(mine) == 1 and mine[0].state == "green"
            assert any(sl.kind == "light" and sl.light_id == mine[0].id for sl in w.geometry.stop_lines)
    assert {CONE, "barrier"} <= kinds["ConstructionObstacle"]
    assert EMERGENCY in kinds["AccidentTwoWays"]
    assert WALKER in kinds["DynamicObjectCrossing"]
    assert "stop_sign" in kinds["VanillaNonSignalizedTurnEncounterStopsign"]


def test_control_limits() -> None:
    w = World()
    route = RouteSpec(1, "ParkedObstacle", 4, 0)
    obs = w.reset(route)
    for _ in range(20):  # 2 s at full throttle from rest
        obs = w.step(Control(throttle=1.0))
    assert 5.0 < obs.ego.speed < 2 * 3.2 + 0.1  # <= 3.2 m/s^2, minus drag
    yaw0 = obs.ego.yaw
    for _ in range(5):
        obs = w.step(Control(throttle=0.3, steer=0.3))
    assert obs.ego.yaw > yaw0 + 0.05  # positive steer turns right (toward +y)
    assert obs.dynamics.angular_velocity[2] > 0  # deg/s, as CARLA
    for _ in range(30):
        obs = w.step(Control(brake=1.0))
    assert obs.ego.speed == 0.0  # full brake stops it and it never reverses
    ys = obs.dynamics.acceleration
    assert len(ys) == 3
    with pytest.raises(TypeError, match="Control or a Trajectory"):
        w.step("faster")


def test_sensors_are_called_only_for_requested_names() -> None:
    class FakeSensors:
        def __init__(self) -> None:
            self.calls: list[tuple[str, ...]] = []
            self.resets = 0

        def reset(self, geometry, weather) -> None:
            self.resets += 1

        def render(self, snapshot, which):
            self.calls.append(tuple(which))
            return {n: np.zeros((4, 4, 3), np.uint8) for n in which}

    fake = FakeSensors()
    w = World(sensors=fake)
    route = RouteSpec(1, "HardBreakRoute", 1, 0)
    obs = w.reset(route, render=["CAM_FRONT", "bev_semantic"])
    obs = w.step(Control())
    assert fake.resets == 1 and fake.calls == [("CAM_FRONT", "bev_semantic")] * 2
    assert set(obs.images) == {"CAM_FRONT", "bev_semantic"}
    obs = w.reset(route)  # an agent that wants nothing: never rendered
    w.step(Control())
    assert len(fake.calls) == 2 and obs.images == {}
    with pytest.raises(ValueError, match="no SensorSuite"):
        World().reset(route, render=["CAM_FRONT"])


def test_metric_info_is_bench2drives(tmp_path: Path) -> None:
    w = World()
    rec, steps, _ = drive(ConstantSpeedAgent(), RouteSpec(1, "HardBreakRoute", 1, 0), w, max_steps=60)
    info = w.metric_info()
    assert list(info) == [str(i) for i in range(steps)]
    for step in info.values():
        assert set(step) == {"acceleration", "angular_velocity", "forward_vector", "right_vector", "location",
                             "rotation"}
        assert all(len(v) == 3 for v in step.values())
        assert math.isclose(np.hypot(*step["forward_vector"][:2]), 1.0)
    path = tmp_path / "metric_info.json"
    path.write_text(json.dumps(info))
    comfort = route_comfort(load_metric_info(path))
    assert 0.0 <= comfort <= 1.0
    assert rec["status"] == "Failed"  # stopped early by max_steps


def test_scenario_parameter_overrides() -> None:
    cfg = WorldConfig(scenario_params={"HardBreakRoute": {"lead_gap": 25.0, "brake_at": [100.0, 101.0]}})
    w = World(cfg)
    w.reset(RouteSpec(1, "HardBreakRoute", 9, 0))
    assert w.scenario.p["lead_gap"] == 25.0 and 100.0 <= w.scenario.p["brake_at"] <= 101.0
    with pytest.raises(ScenarioError, match="HardBreakRoute: unknown scenario parameter"):
        World(WorldConfig(scenario_params={"HardBreakRoute": {"lead_gapp": 1}})).reset(
            RouteSpec(1, "HardBreakRoute", 9, 0))
    with pytest.raises(ValueError, match=r"sim config: unknown key\(s\) \['warp'\]"):
        from_dict(WorldConfig, {"hz": 10, "warp": 9}, "sim config")


def test_scene_labels_see_the_scenario() -> None:
    """Cues appear where the scenario puts them (within 40 m ahead / 30 m behind)."""
    seen: dict[str, set[str]] = {}
    for name, seed in (("YieldToEmergencyVehicle", 3), ("ConstructionObstacle", 3),
                       ("VanillaNonSignalizedTurnEncounterStopsign", 3)):
        w, agent = World(), ExpertAgent()
        route = RouteSpec(1, name, seed, 0)
        obs = w.reset(route)
        agent.reset(route, w.geometry)
        cues: set[str] = set()
        while not w.done and w.t < 25.0:
            obs = w.step(agent.act(obs))
            cues |= set(obs.scene_labels["cues"])
            for c in obs.scene_labels["cues"]:
                d = obs.scene_labels["details"][c]
                assert d["position"] in ("ahead", "behind", "left", "right") and d["distance"] >= 0
        seen[name] = cues
    assert "emergency_vehicle" in seen["YieldToEmergencyVehicle"]
    assert {"construction_zone", "blocked_lane"} <= seen["ConstructionObstacle"]
    assert {"stop_sign", "junction"} <= seen["VanillaNonSignalizedTurnEncounterStopsign"]


def test_scripted_agent_hook() -> None:
    agent = ScriptedAgent(lambda obs, k: Control(throttle=0.4 if k < 10 else 0.0, brake=0.0 if k < 10 else 1.0))
    w = World()
    _, steps, _ = drive(agent, RouteSpec(1, "HardBreakRoute", 1, 0), w, max_steps=30)
    assert steps == 30 and agent.step == 30 and w.ego_speed == 0.0


