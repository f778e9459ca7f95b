"""The CARLA leaderboard agent (deepsight.agents.bench2drive_agent) with the real `carla`
client module: the leaderboard's sensor data in, a carla.VehicleControl out, through the
embedded agent's own loader and sample path. No CARLA server is needed; the leaderboard's
base class is the module's stand-in (the leaderboard is not a pip package)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

carla = pytest.importorskip("carla", reason="the CARLA client: pip install -e '.[carla]'")

from deepsight.agents.bench2drive_agent import (  # noqa: E402
    RIG,
    DeepSightLeaderboardAgent,
    get_entry_point,
    gps_to_world,
)
from deepsight.geometry import compass_to_yaw, wrap_angle  # noqa: E402
from deepsight.metrics.comfort import load_metric_info  # noqa: E402
from tests.test_drive import trained  # noqa: E402, F401  (the tiny trained run fixture)

R = 6378137.0


def world_to_gps(x: float, y: float, lat_ref: float, lon_ref: float) -> tuple[float, float]:
    """CARLA's location -> GNSS (Mercator around the geo-reference), written from its math."""
    scale = math.cos(math.radians(lat_ref))
    mx = scale * math.radians(lon_ref) * R + x
    my = scale * R * math.log(math.tan(math.radians(90.0 + lat_ref) / 2)) - y
    lon = math.degrees(mx / (R * scale))
    lat = math.degrees(2 * math.atan(math.exp(my / (R * scale)))) - 90.0
    return lat, lon


@pytest.mark.parametrize("ref", [(0.0, 0.0), (49.0, 8.4)])
def test_gnss_and_compass_turn_into_carla_world_pose(ref):
    for x, y in [(0.0, 0.0), (153.2, -87.5), (-4000.0, 2500.0)]:
        lat, lon = world_to_gps(x, y, *ref)
        got = gps_to_world(lat, lon, *ref)
        assert got == pytest.approx((x, y), abs=1e-4), (x, y, got)
    # compass: 0 = north = CARLA -y; clockwise, so east (+x) is pi/2
    assert compass_to_yaw(0.0) == pytest.approx(-math.pi / 2)
    assert compass_to_yaw(math.pi / 2) == pytest.approx(0.0, abs=1e-12)
    assert compass_to_yaw(math.pi) == pytest.approx(math.pi / 2)
    # Bench2Drive clips store that compass as theta: their reader (data=bench2drive sets
    # data.format=bench2drive, no theta_offset) turns it into yaw the same way
    import deepsight.schemas  # noqa: F401  (registers the training schemas)
    from deepsight.config import compose
    from deepsight.data.bench2drive import to_workbench

    data = compose("train", ["data=bench2drive", "data.clips=/x"]).data
    assert data.format == "bench2drive" and data.theta_offset == 0.0
    for theta in np.linspace(-math.pi, math.pi, 13):
        a = to_workbench({"x": 0.0, "y": 0.0, "theta": theta, "bounding_boxes": [{"class": "ego_vehicle"}]}, theta, {})
        assert wrap_angle(a["theta"]) == pytest.approx(compass_to_yaw(theta), abs=1e-12)


def frame_data(x: float, y: float, yaw: float, speed: float, rng: np.random.Generator, compass: float | None = None):
    lat, lon = world_to_gps(x, y, 0.0, 0.0)
    heading = yaw + math.pi / 2 if compass is None else compass
    data = {name: (0, rng.integers(0, 255, (900, 1600, 4), dtype=np.uint8)) for name in RIG}
    data["GPS"] = (0, np.array([lat, lon, 0.0]))
    data["IMU"] = (0, np.array([0.5, 0.0, 9.8, 0.0, 0.0, 0.1, heading]))
    data["SPEED"] = (0, {"speed": speed})
    return data


def test_the_agent_drives_a_fake_sensor_frame(trained, tmp_path, monkeypatch):  # noqa: F811
    assert get_entry_point() == "DeepSightLeaderboardAgent"
    agent = DeepSightLeaderboardAgent()
    agent.setup(str(trained))
    sensors = agent.sensors()
    cams = [s for s in sensors if s["type"] == "sensor.camera.rgb"]
    assert [c["id"] for c in cams] == list(RIG) and all(c["width"] == 1600 and c["height"] == 900 for c in cams)
    assert {s["id"] for s in sensors} >= {"GPS", "IMU", "SPEED"}
    # a straight route along +x from (100, 20), with a left turn command 60 m on
    plan = [(carla.Transform(carla.Location(x=100.0 + 10 * k, y=20.0, z=0.0)), 4 if k < 6 else 1) for k in range(12)]
    agent.set_global_plan([({"lat": 0.0, "lon": 0.0}, c) for _, c in plan], plan)
    rng = np.random.default_rng(0)
    controls = []
    for tick in range(6):  # 20 Hz ticks: frames on 0, 2, 4
        compass = float("nan") if tick == 4 else None
        ctl = agent.run_step(frame_data(101.0 + 0.2 * tick, 20.0, 0.0, 2.0, rng, compass), tick * 0.05)
        assert isinstance(ctl, carla.VehicleControl)
        assert 0.0 <= ctl.throttle <= 1.0 and -1.0 <= ctl.steer <= 1.0 and 0.0 <= ctl.brake <= 1.0
        controls.append((ctl.throttle, ctl.steer, ctl.brake))
    assert controls[1] == controls[0] and controls[3] == controls[2]  # the tick between frames repeats
    assert agent.frame == 3 and agent.nan_compass == 1
    anno = agent.agent.frames.anno(0)  # what the sample builder read: the GNSS pose, in metres
    assert anno["x"] == pytest.approx(101.0, abs=1e-3) and anno["y"] == pytest.approx(20.0, abs=1e-3)
    assert anno["theta"] == pytest.approx(0.0, abs=1e-6) and anno["speed"] == pytest.approx(2.0)
    assert (anno["x_target"], anno["y_target"]) == pytest.approx((110.0, 20.0))  # 4 m ahead: the next plan point
    assert (anno["x_command_far"], anno["command_far"]) == (160.0, 1)  # 50 m ahead: the turn
    monkeypatch.setenv("SAVE_PATH", str(tmp_path))
    agent.destroy()
    info = load_metric_info(tmp_path / "metric_info.json")  # one entry per 20 Hz tick, as Bench2Drive logs
    assert len(info) == 6
    assert len((tmp_path / "predictions.jsonl").read_text().splitlines()) == 1  # 3 frames: one replan at 2 Hz
    summary = json.loads((tmp_path / "agent.json").read_text())
    assert summary["replans"] == 1 and summary["nan_compass"] == 1
    assert summary["max_steer_deg"] == {"value": 70.0, "from": "CARLA default"}  # no leaderboard here


def test_the_wheel_angle_is_read_from_the_hero(monkeypatch):
    """The follower's max_steer_deg comes from the hero's physics control when the
    leaderboard's CarlaDataProvider can be asked (a stand-in module here: no server)."""
    import sys
    import types

    from deepsight.agents.bench2drive_agent import (
        AgentConf,
        DeepSightLeaderboardAgent,
        hero_max_steer_deg,
    )

    assert hero_max_steer_deg() is None  # no srunner on this machine
    wheels = [carla.WheelPhysicsControl(max_steer_angle=a) for a in (69.5, 69.5, 0.0, 0.0)]
    hero = types.SimpleNamespace(get_physics_control=lambda: types.SimpleNamespace(wheels=wheels))
    provider = types.SimpleNamespace(get_hero_actor=lambda: hero)
    module = types.ModuleType("srunner.scenariomanager.carla_data_provider")
    module.CarlaDataProvider = provider
    for name in ("srunner", "srunner.scenariomanager"):
        monkeypatch.setitem(sys.modules, name, types.ModuleType(name))
    monkeypatch.setitem(sys.modules, module.__name__, module)
    assert hero_max_steer_deg() == pytest.approx(69.5)
    agent = DeepSightLeaderboardAgent.__new__(DeepSightLeaderboardAgent)
    agent.conf, agent.follower = AgentConf(), None
    assert agent._follower().cfg.max_steer_deg == pytest.approx(69.5) and agent.max_steer_from == "hero physics control"
    agent.conf, agent.follower = AgentConf(follower={"max_steer_deg": 60.0}), None
    assert agent._follower().cfg.max_steer_deg == 60.0 and agent.max_steer_from == "agent config"
    provider.get_hero_actor = lambda: None
    assert hero_max_steer_deg() is None


def test_an_agent_config_that_is_no_mapping_is_named(tmp_path):
    from deepsight.agents.bench2drive_agent import AgentConf

    bad = tmp_path / "agent.yaml"
    bad.write_text("- runs/train/full/seed0\n")
    with pytest.raises(ValueError, match=f"{bad}: an agent config must be a mapping"):
        AgentConf.load(bad)
    bad.write_text("run: x\nreplan: 5\n")
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['replan'\]"):
        AgentConf.load(bad)
