"""Clip writer: Bench2Drive layout and keys, atomic writes, bad input named."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from deepsight.data.clips import ClipError, read_anno
from deepsight.sim.clip_writer import (
    FOLDERS,
    ClipInfo,
    ClipWriteError,
    ClipWriter,
    clip_name,
    is_complete,
)
from deepsight.sim.sensors import CAMERAS, SENSORS, SensorSuite, project
from deepsight.sim.state import CAR, Actor, Control, EgoDynamics, Observation, RoutePoints
from deepsight.sim.weather import make_weather
from tests.conftest import shared_path
from tests.test_sensors import rich_snapshot, straight_road

B2D_KEYS = ["x", "y", "theta", "speed", "acceleration", "angular_velocity", "throttle", "steer", "brake",
            "reverse", "x_command_far", "y_command_far", "command_far", "x_command_near", "y_command_near",
            "command_near", "x_target", "y_target", "next_command", "should_brake", "only_ap_brake", "weather",
            "sensors", "bounding_boxes"]
BOX_KEYS = ["class", "id", "type_id", "location", "rotation", "center", "extent", "speed", "distance"]


def observation(frame: int, t: float) -> Observation:
    snap = rich_snapshot(t)
    snap.frame = frame
    snap.ego.x = 0.5 * frame
    snap.actors.append(Actor(77, CAR, 150.0, 0.0, 0.0, 4.6, 1.9, 1.5))  # beyond 100 m: not annotated
    return Observation(
        frame, t, snap.ego, EgoDynamics((0.5, 0.1, 0.0), (0.0, 0.0, 0.02), 0.3, 0.0, 0.0),
        RoutePoints((30.0, 0.0), (12.0, 0.0), 4, (60.0, 0.0), 3, 3, completion=0.1), snap,
        scene_labels={"scenario": "ParkedObstacle", "cues": ["red_light", "junction"], "details": {"light": 50}},
    )


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("clips")
    suite = SensorSuite()
    weather = make_weather(3)
    suite.reset(straight_road(), weather)
    info = ClipInfo("ParkedObstacle", 2100, 17, 3)
    with ClipWriter(root, info, suite.calibration(), suite.cfg, weather, jpeg_quality=90) as w:
        for i in range(6):
            obs = observation(i, i / 10)
            control = Control(0.0, -0.1, 0.4) if i >= 4 else Control(0.5, 0.05, 0.0)
            w.add(obs, suite.render(obs.snapshot, SENSORS), control, "stop" if i == 5 else "follow_lane")
        path = w.finish({"record": {"status": "Completed"}})
    return path


def test_layout(written: Path):
    assert written.name == "ParkedObstacle_Embedded_Route2100_Weather3" == clip_name("ParkedObstacle", 2100, 3)
    assert sorted(p.name for p in (written / "anno").iterdir()) == [f"{i:05d}.json.gz" for i in range(6)]
    for name in SENSORS:
        ext = "png" if name == "bev_semantic" else "jpg"
        files = sorted(p.name for p in (written / "camera" / FOLDERS[name]).iterdir())
        assert files == [f"{i:05d}.{ext}" for i in range(6)], name
    assert FOLDERS["CAM_BACK_LEFT"] == "rgb_back_left"
    assert is_complete(written)
    assert not any(p.name.startswith(".") for p in written.parent.iterdir())  # no temp folder left


def test_anno_keys_and_values(written: Path):
    rec = read_anno(written / "anno" / "00003.json.gz")
    assert list(rec)[: len(B2D_KEYS)] == B2D_KEYS
    assert rec["x"] == 1.5 and rec["theta"] == 0.0 and rec["speed"] == 5.0
    assert rec["acceleration"] == [0.5, 0.1, 0.0] and rec["angular_velocity"] == [0.0, 0.0, 0.02]
    assert (rec["throttle"], rec["steer"], rec["brake"], rec["reverse"]) == (0.5, 0.05, 0.0, False)
    assert (rec["x_command_near"], rec["command_near"], rec["x_command_far"], rec["command_far"]) == (12.0, 4, 60.0, 3)
    assert (rec["x_target"], rec["y_target"], rec["next_command"]) == (30.0, 0.0, 3)
    assert rec["weather"]["id"] == 3 and len(rec["weather"]["sky"]) == 3
    # should_brake follows the expert's decision; only_ap_brake a brake that decision did not ask for.
    flags = [(read_anno(written / "anno" / f"{i:05d}.json.gz")["should_brake"],
              read_anno(written / "anno" / f"{i:05d}.json.gz")["only_ap_brake"]) for i in range(6)]
    assert flags == [(0, 0)] * 4 + [(0, 1), (1, 0)]
    labels = rec["scene_labels"]
    assert labels == {"scenario": "ParkedObstacle", "cues": ["red_light", "junction"], "details": {"light": 50},
                      "expert_action": "follow_lane"}


def test_bounding_boxes(written: Path):
    rec = read_anno(written / "anno" / "00000.json.gz")
    boxes = rec["bounding_boxes"]
    ego = boxes[0]
    assert ego["class"] == "ego_vehicle" and ego["id"] == "0"
    assert ego["extent"] == [2.45, 1.0, 0.75] and ego["center"] == [0.0, 0.0, 0.75]
    np.testing.assert_allclose(ego["world2ego"], np.eye(4), atol=1e-12)
    for b in boxes + rec["static_props"]:
        assert all(k in b for k in BOX_KEYS), b
    by_id = {b["id"]: b for b in boxes}
    assert "77" not in by_id  # 150 m away
    assert {b["class"] for b in boxes} == {"ego_vehicle", "vehicle", "walker", "traffic_light", "traffic_sign"}
    assert {b["type_id"] for b in rec["static_props"]} == {"static.prop.constructioncone", "static.prop.streetbarrier"}
    assert all(b["class"] == "static_prop" and "world2sign" in b for b in rec["static_props"])
    light = by_id["50"]
    assert light["state"] == "red" and light["affects_ego"] is True and "world2sign" in light
    ev = by_id["4"]
    assert ev["siren"] is True and ev["state"] == "dynamic" and ev["distance"] == pytest.approx(math.hypot(25.0, 3.5), abs=1e-6)
    walker = by_id["5"]
    assert walker["rotation"] == [0.0, 0.0, 90.0] and "world2ped" in walker
    # world2vehicle takes the box's own centre to its local origin.
    truck = by_id["2"]
    local = np.asarray(truck["world2vehicle"]) @ np.array([*truck["location"], 1.0])
    np.testing.assert_allclose(local[:3], 0.0, atol=1e-9)


def test_sensors_entry_projects_boxes(written: Path):
    rec = read_anno(written / "anno" / "00004.json.gz")
    assert list(rec["sensors"]) == list(CAMERAS)
    cam = rec["sensors"]["CAM_FRONT"]
    K, w2c, c2e = (np.asarray(cam[k]) for k in ("intrinsic", "world2cam", "cam2ego"))
    assert (cam["image_size_x"], cam["image_size_y"], cam["fov"]) == (140, 84, 70.0)
    np.testing.assert_allclose(c2e[:3, 3], [0.8, 0.0, 1.6])
    np.testing.assert_allclose(cam["location"], [2.0 + 0.8, 0.0, 1.6], atol=1e-9)  # ego at x = 0.5 * 4
    # The car 15 m ahead, as Bench2Drive's tools project it, is inside the front image.
    car = next(b for b in rec["bounding_boxes"] if b["id"] == "1")
    uv, depth = project(np.array([car["center"]]), K, w2c)
    assert depth[0] > 10 and 0 <= uv[0, 0] < 140 and 0 <= uv[0, 1] < 84
    # The middle of its rear face at 0.6 m (the body, below the cabin glass) shows its red paint.
    rear = np.array([[car["center"][0] - car["extent"][0], car["center"][1], 0.6]])
    uv, _ = project(rear, K, w2c)
    img = cv2.cvtColor(cv2.imread(str(written / "camera" / "rgb_front" / "00004.jpg")), cv2.COLOR_BGR2RGB)
    r, g, b = img[tuple(np.round(uv[0, ::-1]).astype(int))].astype(int)
    assert r > 110 and r > g + 60 and r > b + 60, (r, g, b)


def test_images_round_trip(written: Path, tmp_path: Path):
    suite = SensorSuite()
    suite.reset(straight_road(), make_weather(3))
    out = suite.render(observation(2, 0.2).snapshot, SENSORS)
    sem = cv2.imread(str(written / "camera" / "bev_semantic" / "00002.png"), cv2.IMREAD_UNCHANGED)
    assert sem.dtype == np.uint8 and np.array_equal(sem, out["bev_semantic"])  # lossless
    front = cv2.cvtColor(cv2.imread(str(written / "camera" / "rgb_front" / "00002.jpg")), cv2.COLOR_BGR2RGB)
    assert front.shape == (84, 140, 3) and np.abs(front.astype(int) - out["CAM_FRONT"]).mean() < 6


def test_meta(written: Path):
    meta = json.loads((written / "meta.json").read_text())
    assert meta["scenario"] == "ParkedObstacle" and meta["route_id"] == 2100 and meta["seed"] == 17
    assert meta["weather_id"] == 3 and meta["town"] == "Embedded" and meta["hz"] == 10 and meta["frames"] == 6
    assert meta["cameras"]["CAM_BACK"] == {"width": 140, "height": 84, "fov": 110.0, "folder": "rgb_back"}
    assert meta["bev"] == {"size": 128, "meters_per_pixel": 0.5, "ego_pixel": [64, 64]}
    assert meta["bev_classes"]["7"] == "emergency vehicle" and meta["expert"] == "think2drive-embedded"
    assert meta["record"] == {"status": "Completed"} and meta["jpeg_quality"] == 90


def test_contract_checker_passes(written: Path):
    tool = shared_path("tools", "b2d_contract.py")
    r = subprocess.run([sys.executable, str(tool), "clip", str(written)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_data_reader_opens_it(written: Path):
    from deepsight.data.clips import open_clip

    clip = open_clip(written, cameras=tuple(FOLDERS.values()))
    assert clip.frames == 6 and clip.meta["frames"] == 6
    assert clip.image("bev_semantic", 1).shape == (128, 128)
    assert clip.image("rgb_back", 1).shape == (84, 140, 3)


def test_interrupted_clip_leaves_nothing(tmp_path: Path):
    suite = SensorSuite()
    weather = make_weather(0)
    suite.reset(straight_road(), weather)
    info = ClipInfo("HardBreakRoute", 5, 1, 0)
    with pytest.raises(RuntimeError, match="boom"):
        with ClipWriter(tmp_path, info, suite.calibration(), suite.cfg, weather) as w:
            obs = observation(0, 0.0)
            w.add(obs, suite.render(obs.snapshot, SENSORS), Control(), "follow_lane")
            assert (tmp_path / f".{info.name}.tmp" / "anno" / "00000.json.gz").is_file()
            assert not is_complete(tmp_path / f".{info.name}.tmp")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    # A leftover temp folder (a killed process) is replaced by the next writer.
    (tmp_path / f".{info.name}.tmp" / "anno").mkdir(parents=True)
    with ClipWriter(tmp_path, info, suite.calibration(), suite.cfg, weather) as w:
        obs = observation(0, 0.0)
        w.add(obs, suite.render(obs.snapshot, SENSORS), Control(), "follow_lane")
        final = w.finish()
    assert [p.name for p in tmp_path.iterdir()] == [info.name] and is_complete(final)
    with pytest.raises(FileExistsError, match="already exists"):
        ClipWriter(tmp_path, info, suite.calibration(), suite.cfg, weather)


def test_bad_input_is_named(tmp_path: Path):
    suite = SensorSuite()
    weather = make_weather(0)
    suite.reset(straight_road(), weather)
    obs = observation(0, 0.0)
    images = suite.render(obs.snapshot, SENSORS)
    with ClipWriter(tmp_path, ClipInfo("X", 1, 1, 0), suite.calibration(), suite.cfg, weather) as w:
        with pytest.raises(ClipWriteError, match="images lack.*bev_semantic"):
            w.add(obs, {k: v for k, v in images.items() if k != "bev_semantic"}, Control(), "follow_lane")
        with pytest.raises(ClipWriteError, match="CAM_FRONT is"):
            w.add(obs, images | {"CAM_FRONT": images["CAM_FRONT"][:40]}, Control(), "follow_lane")
        with pytest.raises(ClipWriteError, match="'drift'"):
            w.add(obs, images, Control(), "drift")
        with pytest.raises(ClipWriteError, match="control.brake"):
            w.add(obs, images, Control(brake=1.5), "follow_lane")
        obs.scene_labels["cues"] = ["rain"]
        with pytest.raises(ClipWriteError, match="rain"):
            w.add(obs, images, Control(), "follow_lane")
        with pytest.raises(ClipWriteError, match="no frames"):
            w.finish()
    obs = observation(0, 0.0)
    obs.snapshot.actors.append(Actor(5, "bicycle", 1.0, 1.0, 0.0, 1.8, 0.6, 1.6))
    with ClipWriter(tmp_path, ClipInfo("X", 2, 1, 0), suite.calibration(), suite.cfg, weather) as w:
        with pytest.raises(ClipWriteError, match="bicycle"):
            w.add(obs, images, Control(), "follow_lane")
    with pytest.raises(ClipWriteError, match="jpeg_quality"):
        ClipWriter(tmp_path, ClipInfo("X", 3, 1, 0), suite.calibration(), suite.cfg, weather, jpeg_quality=0)
    assert list(tmp_path.iterdir()) == []


def test_read_anno_names_a_broken_file(tmp_path: Path):
    bad = tmp_path / "00000.json.gz"
    bad.write_bytes(b"not gzip")
    with pytest.raises(ClipError, match="00000.json.gz: unreadable annotation"):
        read_anno(bad)
