"""Cameras of the embedded world on hand-made maps and snapshots (no world engine needed)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from deepsight.config import from_dict
from deepsight.sim.bev import MapError
from deepsight.sim.sensors import (
    CAM_TO_OPTICAL,
    CAMERA_MOUNTS,
    CAMERAS,
    SENSORS,
    SensorConfig,
    SensorSuite,
    _clip_near,
    project,
    world2cam,
)
from deepsight.sim.state import (
    BARRIER,
    CAR,
    CONE,
    EGO,
    EMERGENCY,
    STOP_SIGN,
    TRAFFIC_LIGHT,
    TRUCK,
    WALKER,
    Actor,
    Lane,
    MapGeometry,
    Snapshot,
    StopLine,
)
from deepsight.sim.weather import make_weather

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------- fixtures (also used by test_bev)


def straight_road(length: float = 200.0) -> MapGeometry:
    """Along +x: an opposite lane (y = -3.5), the ego lane (y = 0), a right lane (y = 3.5),
    a shoulder and a sidewalk on the right; a light-governed stop line at x = 40 across the
    ego lane and a stop-sign line at x = 40 across the right lane; the route along y = 0."""
    xs = np.linspace(-60.0, length, 131)

    def line(y: float, reverse: bool = False) -> np.ndarray:
        pts = np.stack([xs, np.full_like(xs, y)], axis=1)
        return pts[::-1] if reverse else pts

    lanes = [
        Lane("opposite", line(-3.5, reverse=True), 3.5, left_marking="double", right_marking="solid"),
        Lane("ego", line(0.0), 3.5, left_marking="double", right_marking="dashed", on_route=True),
        Lane("right", line(3.5), 3.5, left_marking="dashed", right_marking="solid"),
        Lane("shoulder", line(6.25), 2.0, left_marking="none", right_marking="none", kind="shoulder"),
        Lane("sidewalk", line(8.5), 2.5, left_marking="none", right_marking="none", kind="sidewalk"),
    ]
    stops = [StopLine((40.0, -1.75), (40.0, 1.75), "light", 50), StopLine((40.0, 1.75), (40.0, 5.25), "stop")]
    return MapGeometry(lanes, stops, route=line(0.0)[30:])


def ego_at(x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> Actor:
    return Actor(0, EGO, x, y, yaw, 4.9, 2.0, 1.5, speed=5.0)


def car(id: int, x: float, y: float, yaw: float = 0.0, kind: str = CAR, **kw) -> Actor:
    dims = {CAR: (4.6, 1.9, 1.5), TRUCK: (8.0, 2.5, 3.4), EMERGENCY: (5.5, 2.1, 2.3)}[kind]
    return Actor(id, kind, x, y, yaw, *dims, color=kw.pop("color", (40, 40, 200)), **kw)


def rich_snapshot(t: float = 0.0, light: str = "red") -> Snapshot:
    """One actor of every kind around the ego."""
    actors = [
        car(1, 15.0, 0.0),
        car(2, 30.0, 3.5, kind=TRUCK, color=(30, 140, 200)),
        car(3, -12.0, 0.0, color=(200, 60, 40)),
        car(4, -25.0, 3.5, kind=EMERGENCY, color=(230, 230, 230), siren=True),
        Actor(5, WALKER, 20.0, 8.0, math.pi / 2, 0.5, 0.6, 1.75, color=(30, 160, 60), speed=1.2),
        Actor(6, CONE, 12.0, 2.0, 0.0, 0.4, 0.4, 0.7),
        Actor(50, TRAFFIC_LIGHT, 41.0, 6.0, math.pi, 0.4, 0.4, 4.0, state=light, affects_ego=True),
        Actor(8, BARRIER, 25.0, -1.5, math.pi / 2, 2.0, 0.4, 1.0, color=(20, 120, 230)),
        Actor(9, STOP_SIGN, 39.0, 5.8, math.pi, 0.1, 0.8, 2.5),
        car(10, 2.0, -3.5, math.pi, color=(50, 50, 50)),
    ]
    return Snapshot(frame=int(round(t * 10)), t=t, ego=ego_at(), actors=actors, lights={50: light})


@pytest.fixture(scope="module")
def suite() -> SensorSuite:
    s = SensorSuite(SensorConfig())
    s.reset(straight_road(), make_weather(0))
    return s


def changed(suite: SensorSuite, snap: Snapshot, cam: str) -> np.ndarray:
    """Mask [H, W] of pixels that the snapshot's actors change in `cam`."""
    empty = Snapshot(snap.frame, snap.t, snap.ego, [], snap.lights)
    a, b = suite.render(snap, [cam])[cam], suite.render(empty, [cam])[cam]
    return (a != b).any(axis=-1)


def box_corners(a: Actor) -> np.ndarray:
    """The 8 world corners [8, 3] of an actor's box."""
    fp = a.corners()
    return np.vstack([np.c_[fp, np.full(4, a.z)], np.c_[fp, np.full(4, a.z + a.height)]])


# ---------------------------------------------------------------- tests


def test_shapes_and_dtypes(suite: SensorSuite):
    out = suite.render(rich_snapshot(), SENSORS)
    assert list(out) == list(SENSORS)
    for cam in CAMERAS:
        assert out[cam].shape == (84, 140, 3) and out[cam].dtype == np.uint8
    assert out["rgb_top_down"].shape == (128, 128, 3) and out["rgb_top_down"].dtype == np.uint8
    assert out["bev_semantic"].shape == (128, 128) and out["bev_semantic"].dtype == np.uint8
    # Only what is asked for, in the asked order.
    assert list(suite.render(rich_snapshot(), ["bev_semantic", "CAM_BACK"])) == ["bev_semantic", "CAM_BACK"]


def test_resolutions_are_configurable():
    s = SensorSuite(SensorConfig(width=56, height=28, cameras=("CAM_FRONT", "CAM_BACK"),
                                 bev={"size": 64, "meters_per_pixel": 1.0}))
    s.reset(straight_road(), make_weather(1))
    out = s.render(rich_snapshot(), s.names)
    assert set(out) == {"CAM_FRONT", "CAM_BACK", "rgb_top_down", "bev_semantic"}
    assert out["CAM_FRONT"].shape == (28, 56, 3)
    assert out["bev_semantic"].shape == (64, 64)
    assert s.calibration()["CAM_FRONT"]["intrinsic"][0, 2] == 28.0


def test_calibration_matches_bench2drive_mounts(suite: SensorSuite):
    cal = suite.calibration()
    assert list(cal) == list(CAMERAS)
    for name, mount in CAMERA_MOUNTS.items():
        K, c2e = cal[name]["intrinsic"], cal[name]["cam2ego"]
        f = 140 / (2 * math.tan(math.radians(mount.fov) / 2))
        np.testing.assert_allclose(K, [[f, 0, 70], [0, f, 42], [0, 0, 1]])
        np.testing.assert_allclose(c2e[:3, 3], [mount.x, mount.y, mount.z])
        yaw = math.radians(mount.yaw)
        np.testing.assert_allclose(c2e[:3, 0], [math.cos(yaw), math.sin(yaw), 0], atol=1e-12)  # optical axis
    assert math.isclose(cal["CAM_FRONT"]["intrinsic"][0, 0], 99.98, abs_tol=0.01)


def test_world2cam_and_projection():
    ego = ego_at(10.0, -4.0, 0.6)
    cal = SensorSuite().calibration()
    for name in CAMERAS:
        w2c = world2cam(ego, cal[name]["cam2ego"])
        m = CAMERA_MOUNTS[name]
        # The camera origin in world coordinates is the mount carried by the ego pose.
        cam_world = np.linalg.inv(w2c)[:3, 3]
        c, s = math.cos(ego.yaw), math.sin(ego.yaw)
        np.testing.assert_allclose(cam_world, [ego.x + c * m.x - s * m.y, ego.y + s * m.x + c * m.y, m.z], atol=1e-9)
        # A point 10 m along the optical axis at camera height lands on the principal point.
        yaw = ego.yaw + math.radians(m.yaw)
        p = cam_world + 10 * np.array([math.cos(yaw), math.sin(yaw), 0.0])
        uv, depth = project(p[None], cal[name]["intrinsic"], w2c)
        np.testing.assert_allclose(uv[0], [70, 42], atol=1e-9)
        assert math.isclose(depth[0], 10.0)
    # Bench2Drive's axis swap: camera (x fwd, y right, z up) -> optical (y, -z, x).
    np.testing.assert_array_equal(CAM_TO_OPTICAL @ np.array([1.0, 2.0, 3.0]), [2.0, -3.0, 1.0])


def test_vehicle_ahead_is_in_front_camera_not_back(suite: SensorSuite):
    ahead = Snapshot(0, 0.0, ego_at(), [car(1, 15.0, 0.0)])
    front, back = changed(suite, ahead, "CAM_FRONT"), changed(suite, ahead, "CAM_BACK")
    assert front.sum() > 100 and back.sum() == 0
    behind = Snapshot(0, 0.0, ego_at(), [car(1, -15.0, 0.0)])
    assert changed(suite, behind, "CAM_BACK").sum() > 100 and changed(suite, behind, "CAM_FRONT").sum() == 0


@pytest.mark.parametrize("cam,pos", [("CAM_FRONT", (15.0, 1.5)), ("CAM_BACK", (-14.0, -2.0)),
                                     ("CAM_FRONT_RIGHT", (8.0, 8.0)), ("CAM_BACK_LEFT", (-5.0, -9.0))])
def test_pixels_match_the_projection_of_the_box(suite: SensorSuite, cam: str, pos: tuple[float, float]):
    ego = ego_at(3.0, 0.5, 0.2)
    c, s = math.cos(ego.yaw), math.sin(ego.yaw)
    x, y = ego.x + c * pos[0] - s * pos[1], ego.y + s * pos[0] + c * pos[1]
    actor = car(1, x, y, 0.5, color=(0, 0, 255))
    mask = changed(suite, Snapshot(0, 0.0, ego, [actor]), cam)
    cal = suite.calibration()[cam]
    uv, depth = project(box_corners(actor), cal["intrinsic"], world2cam(ego, cal["cam2ego"]))
    assert (depth > 0).all()
    rows, cols = np.nonzero(mask)
    # The drawn pixels fill the projected box's image rectangle (within a pixel), clipped to the image.
    lo = np.clip(uv.min(0), 0, [139, 83])
    hi = np.clip(uv.max(0), 0, [139, 83])
    assert abs(cols.min() - lo[0]) <= 1.5 and abs(cols.max() - hi[0]) <= 1.5
    assert abs(rows.max() - hi[1]) <= 1.5
    assert rows.min() >= lo[1] - 1.5  # the roof is a narrower cabin, so the top may sit lower


def test_traffic_light_colour_follows_state(suite: SensorSuite):
    ego = ego_at()
    cal = suite.calibration()["CAM_FRONT"]
    w2c = world2cam(ego, cal["cam2ego"])
    light = Actor(50, TRAFFIC_LIGHT, 9.0, 1.0, math.pi, 0.4, 0.4, 4.0)
    # Lamp centres, top to bottom (red, yellow, green), on the face toward the ego.
    hh = 0.9
    lamps = {name: np.array([[9.0 - 0.22, 1.0, 4.0 - hh / 2 + (1 - k) * hh * 0.3]])
             for k, name in enumerate(("red", "yellow", "green"))}
    seen = {}
    for state in ("red", "yellow", "green"):
        light.state = state
        img = suite.render(Snapshot(0, 0.0, ego, [light], {50: state}), ["CAM_FRONT"])["CAM_FRONT"]
        seen[state] = {}
        for name, p in lamps.items():
            uv, _ = project(p, cal["intrinsic"], w2c)
            u, v = np.round(uv[0]).astype(int)
            seen[state][name] = img[v, u].astype(int)
        r, g, b = seen[state][state]
        if state == "red":
            assert r > 200 and g < 90 and b < 90
        elif state == "green":
            assert g > 200 and r < 90
        else:
            assert r > 200 and g > 170 and b < 60
        # The other two lamps are dark.
        for other in set(lamps) - {state}:
            assert seen[state][other].max() < 100, (state, other, seen[state][other])
    # Snapshot.lights wins over an actor's stale state (the world updates the dict each step).
    light.state = "green"
    img = suite.render(Snapshot(0, 0.0, ego, [light], {50: "red"}), ["CAM_FRONT"])["CAM_FRONT"]
    uv, _ = project(lamps["red"], cal["intrinsic"], w2c)
    u, v = np.round(uv[0]).astype(int)
    assert img[v, u][0] > 200


def test_near_plane_clipping_keeps_boxes_on_their_side(suite: SensorSuite):
    # A truck alongside on the left, from 3 m behind the front camera to 5 m ahead of it.
    ego = ego_at()
    truck = car(1, 1.5, -3.0, kind=TRUCK)
    cal = suite.calibration()["CAM_FRONT"]
    _, depth = project(box_corners(truck), cal["intrinsic"], world2cam(ego, cal["cam2ego"]))
    assert (depth < 0).any() and (depth > 0.1).any()  # it really straddles the camera plane
    mask = changed(suite, Snapshot(0, 0.0, ego, [truck]), "CAM_FRONT")
    assert mask[:, :40].sum() > 500  # the visible front of the truck fills the left edge
    assert mask[:, 70:].sum() == 0  # and nothing smears across to the right
    # Same for the side camera, whose plane cuts the box diagonally.
    assert changed(suite, Snapshot(0, 0.0, ego, [truck]), "CAM_FRONT_RIGHT")[:, 70:].sum() == 0


def test_clip_near_polygon():
    quad = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, -1.0], [1.0, 0.0, 3.0], [0.0, 0.0, 3.0]])
    out = _clip_near(quad, 0.5)
    assert len(out) == 4 and (out[:, 2] >= 0.5 - 1e-12).all()
    np.testing.assert_allclose(sorted(out[:, 2]), [0.5, 0.5, 3.0, 3.0])
    assert len(_clip_near(quad - [0, 0, 10], 0.5)) == 0  # wholly behind


def test_rendering_is_deterministic():
    a, b = SensorSuite(), SensorSuite()
    for s in (a, b):
        s.reset(straight_road(), make_weather(3))
    ra, rb = a.render(rich_snapshot(0.3), SENSORS), b.render(rich_snapshot(0.3), SENSORS)
    for name in SENSORS:
        assert np.array_equal(ra[name], rb[name]), name
    assert np.array_equal(a.render(rich_snapshot(0.3), SENSORS)["CAM_BACK"], ra["CAM_BACK"])


def test_siren_lights_alternate(suite: SensorSuite):
    ego = ego_at()
    ev = car(4, -12.0, 0.0, kind=EMERGENCY, color=(230, 230, 230), siren=True)
    frames = [suite.render(Snapshot(0, t, ego, [ev]), ["CAM_BACK"])["CAM_BACK"] for t in (0.0, 0.2, 0.4)]
    assert not np.array_equal(frames[0], frames[1])  # the lit light swaps every 0.2 s
    assert np.array_equal(frames[0], frames[2])
    ev.siren = False
    quiet = [suite.render(Snapshot(0, t, ego, [ev]), ["CAM_BACK"])["CAM_BACK"] for t in (0.0, 0.2)]
    assert np.array_equal(quiet[0], quiet[1])


def test_every_actor_kind_is_drawn(suite: SensorSuite):
    snap = rich_snapshot()
    cams = {a.id: [] for a in snap.actors}
    for a in snap.actors:
        one = Snapshot(0, 0.0, snap.ego, [a], snap.lights)
        cams[a.id] = [c for c in CAMERAS if changed(suite, one, c).any()]
    assert all(cams.values()), cams
    assert "CAM_FRONT" in cams[1] and "CAM_BACK" in cams[3]


def test_weather_changes_the_look():
    day, night = SensorSuite(), SensorSuite()
    day.reset(straight_road(), make_weather(0))
    night.reset(straight_road(), make_weather(4))  # the night look
    d = day.render(rich_snapshot(), ["CAM_FRONT"])["CAM_FRONT"].mean()
    n = night.render(rich_snapshot(), ["CAM_FRONT"])["CAM_FRONT"].mean()
    assert n < 0.75 * d


def test_bad_input_is_named():
    s = SensorSuite()
    with pytest.raises(RuntimeError, match="before reset"):
        s.render(rich_snapshot(), ["CAM_FRONT"])
    s.reset(straight_road(), make_weather(0))
    with pytest.raises(ValueError, match="CAM_TOP"):
        s.render(rich_snapshot(), ["CAM_TOP"])
    snap = rich_snapshot()
    snap.actors.append(Actor(99, "bicycle", 5.0, 0.0, 0.0, 1.8, 0.6, 1.6))
    with pytest.raises(MapError, match="bicycle"):
        s.render(snap, ["CAM_FRONT"])
    with pytest.raises(ValueError, match="fov"):
        from_dict(SensorConfig, {"fov": 90}, "sensors")
    with pytest.raises(ValueError, match="CAM_TOP"):
        SensorConfig(cameras=("CAM_TOP",))
    bad = straight_road()
    bad.lanes[0].left_marking = "zigzag"
    with pytest.raises(MapError, match="opposite.*zigzag"):
        SensorSuite().reset(bad, make_weather(0))


def test_yaml_mirrors_the_dataclass():
    d = yaml.safe_load((ROOT / "conf" / "sensors" / "default.yaml").read_text())
    assert from_dict(SensorConfig, d, "sensors") == SensorConfig()
