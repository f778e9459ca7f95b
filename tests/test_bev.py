"""Ego-centred BEV maps: conventions, class ids at known places, priorities."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from deepsight.config import from_dict
from deepsight.conventions import (
    BEV_CLASSES,
    EGO_CLASS,
    EMERGENCY_CLASS,
    LIGHT_GREEN,
    LIGHT_RED,
    LIGHT_YELLOW,
    MARKING,
    OBSTACLE,
    ROAD,
    ROUTE,
    SIDEWALK,
    STOP,
    UNLABELED,
    VEHICLE,
    WALKER_CLASS,
)
from deepsight.sim.bev import (
    BevConfig,
    BevRenderer,
    dash_pieces,
    world_to_bev,
)
from deepsight.sim.state import CONE, TRAFFIC_LIGHT, WALKER, Actor, Snapshot
from tests.test_sensors import car, ego_at, rich_snapshot, straight_road

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bev() -> BevRenderer:
    r = BevRenderer(BevConfig())
    r.reset(straight_road())
    return r


def sem_of(bev: BevRenderer, snap: Snapshot) -> np.ndarray:
    return bev.render(snap)[1]


def test_class_table_is_the_documented_one():
    doc = (ROOT / "docs" / "data_format.md").read_text()
    rows = re.findall(r"^\| (\d+) \| ([^|]+?) \| (\d+) \| ([^|]+?) \|$", doc, flags=re.M)
    documented = {}
    for a, na, b, nb in rows:
        documented[int(a)] = na.strip()
        documented[int(b)] = nb.strip()
    assert documented == BEV_CLASSES


def test_shapes_and_the_ego_pixel(bev: BevRenderer):
    rgb, sem = bev.render(Snapshot(0, 0.0, ego_at(), []))
    assert rgb.shape == (128, 128, 3) and rgb.dtype == np.uint8
    assert sem.shape == (128, 128) and sem.dtype == np.uint8
    assert BevConfig().ego_pixel == (64, 64)
    assert sem[64, 64] == EGO_CLASS
    # The ego box (4.9 m x 2.0 m) is ~10 px tall and ~4 px wide, heading up.
    rows, cols = np.nonzero(sem == EGO_CLASS)
    assert 9 <= rows.max() - rows.min() + 1 <= 11 and 3 <= cols.max() - cols.min() + 1 <= 5


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.4])
def test_actor_ten_metres_ahead_is_twenty_pixels_up(bev: BevRenderer, yaw: float):
    ego = ego_at(5.0, 0.0, yaw)
    ahead = car(1, ego.x + 10 * math.cos(yaw), ego.y + 10 * math.sin(yaw), yaw)
    right = Actor(2, WALKER, ego.x - 6 * math.sin(yaw), ego.y + 6 * math.cos(yaw), 0.0, 0.5, 0.6, 1.7)
    sem = sem_of(bev, Snapshot(0, 0.0, ego, [ahead, right]))
    assert sem[44, 64] == VEHICLE  # 10 m / 0.5 m/px = 20 px above the centre row 64
    assert sem[64, 76] == WALKER_CLASS  # 6 m to the right: 12 px right of the centre column
    np.testing.assert_allclose(world_to_bev(np.array([ahead.x, ahead.y]), ego, BevConfig()), [64, 44], atol=1e-9)


def test_static_classes_at_known_places(bev: BevRenderer):
    sem = sem_of(bev, Snapshot(0, 0.0, ego_at(), []))
    cfg = BevConfig()

    def at(x: float, y: float) -> int:
        c, r = np.round(world_to_bev(np.array([x, y]), ego_at(), cfg)).astype(int)
        return int(sem[r, c])

    assert at(20.0, 0.0) == ROUTE  # the route runs along the ego lane centre
    assert at(20.0, 3.5) == ROAD  # the right lane, off the route
    assert at(20.0, 6.25) == SIDEWALK  # shoulder
    assert at(20.0, 8.5) == SIDEWALK  # sidewalk
    assert at(20.0, 20.0) == UNLABELED  # off the map
    # Lines a pixel wide: the double line between the ego and the opposite lane, the solid
    # right edge (both lie on pixel borders, so one of the two pixels holds them).
    assert MARKING in (at(20.0, -1.75 - 0.25), at(20.0, -1.75 + 0.25))
    assert MARKING in (at(20.0, 5.25 - 0.25), at(20.0, 5.25 + 0.25))
    # A dashed line: 3 m on, 5 m off, along y = 1.75 (64 m of it in view).
    col = 64 + int(round(1.75 / 0.5))
    along = sem[:, col]
    assert 0.25 < np.mean(along == MARKING) < 0.5


def test_stop_lines_take_the_state_of_their_light(bev: BevRenderer):
    ego = ego_at(25.0, 0.0)  # the stop lines at x = 40 are 15 m ahead: row 34
    for state, cls in (("red", LIGHT_RED), ("yellow", LIGHT_YELLOW), ("green", LIGHT_GREEN)):
        sem = sem_of(bev, Snapshot(0, 0.0, ego, [], {50: state}))
        assert sem[34, 64] == cls  # the ego lane's line, governed by light 50
        assert sem[34, 71] == STOP  # the right lane's stop-sign line
    # A light the snapshot does not list takes its actor's state.
    light = Actor(50, TRAFFIC_LIGHT, 41.0, 6.0, math.pi, 0.4, 0.4, 4.0, state="green")
    assert sem_of(bev, Snapshot(0, 0.0, ego, [light]))[34, 64] == LIGHT_GREEN


def test_every_kind_has_its_class(bev: BevRenderer):
    snap = rich_snapshot()
    sem = sem_of(bev, snap)
    cfg = BevConfig()
    expect = {1: VEHICLE, 2: VEHICLE, 3: VEHICLE, 4: EMERGENCY_CLASS, 5: WALKER_CLASS, 6: OBSTACLE,
              8: OBSTACLE, 10: VEHICLE}
    for a in snap.actors:
        if a.id in expect:
            c, r = np.round(world_to_bev(np.array([a.x, a.y]), snap.ego, cfg)).astype(int)
            assert sem[r, c] == expect[a.id], (a.kind, sem[r, c])
    # The light (at 41 m, outside the 32 m half-width) is out of view; move the ego up.
    near = Snapshot(0, 0.0, ego_at(30.0, 0.0), snap.actors, snap.lights)
    sem = sem_of(bev, near)
    for a in snap.actors:
        if a.id in (50, 9):
            c, r = np.round(world_to_bev(np.array([a.x, a.y]), near.ego, cfg)).astype(int)
            assert sem[r, c] == (LIGHT_RED if a.id == 50 else STOP)


def test_priority_order(bev: BevRenderer):
    ego = ego_at()
    # A cone under a car (a crash) shows the car; a walker on a cone shows the walker.
    crash = [car(1, 12.0, 0.0), Actor(2, CONE, 12.0, 0.0, 0.0, 0.4, 0.4, 0.7),
             Actor(3, WALKER, -10.0, 0.0, 0.0, 0.5, 0.6, 1.7), Actor(4, CONE, -10.0, 0.0, 0.0, 0.4, 0.4, 0.7)]
    sem = sem_of(bev, Snapshot(0, 0.0, ego, crash))
    assert sem[40, 64] == VEHICLE and sem[84, 64] == WALKER_CLASS
    # The ego is drawn last: a vehicle overlapping it does not hide it.
    assert sem_of(bev, Snapshot(0, 0.0, ego, [car(1, 1.0, 0.0)]))[64, 64] == EGO_CLASS
    # Vehicles cover the route and the markings.
    assert sem_of(bev, Snapshot(0, 0.0, ego, [car(1, 12.0, 1.75)]))[40, 67] == VEHICLE


def test_rotating_the_ego_rotates_the_world(bev: BevRenderer):
    # Heading up always: ego at yaw 0 on the road vs. the same spot with the map rotated
    # is not testable without a second map, so compare the drawn actors' layout instead.
    a = sem_of(bev, Snapshot(0, 0.0, ego_at(0, 0, 0.0), [car(1, 10, 0), car(2, 0, 6, math.pi / 2)]))
    yaw = 1.1
    c, s = math.cos(yaw), math.sin(yaw)

    def rot(x: float, y: float) -> tuple[float, float]:
        return c * x - s * y, s * x + c * y

    b = sem_of(bev, Snapshot(0, 0.0, ego_at(0, 0, yaw), [car(1, *rot(10, 0), yaw), car(2, *rot(0, 6), yaw + math.pi / 2)]))
    cls = (VEHICLE, EGO_CLASS)
    ma, mb = np.isin(a, cls), np.isin(b, cls)
    assert ma.sum() > 60 and (ma & mb).sum() >= 0.9 * ma.sum()


def test_rgb_top_down_colours_follow_classes(bev: BevRenderer):
    from deepsight.conventions import BEV_COLORS

    rgb, sem = bev.render(rich_snapshot())
    for cls in (ROAD, SIDEWALK, VEHICLE, EGO_CLASS):
        inside = (sem == cls)
        if cls == VEHICLE:
            inside &= np.roll(inside, 1, 0) & np.roll(inside, -1, 0)  # not the heading mark's edge
        px = rgb[inside].astype(int)
        close = (np.abs(px - BEV_COLORS[cls]).max(axis=1) <= 40).mean()
        assert close > 0.5, (cls, close)


def test_dash_pieces():
    line = np.array([[0.0, 0.0], [20.0, 0.0]])
    pieces = dash_pieces(line, 3.0, 5.0)
    assert [tuple(p[[0, -1], 0]) for p in pieces] == [(0.0, 3.0), (8.0, 11.0), (16.0, 19.0)]


def test_bev_config_errors():
    with pytest.raises(ValueError, match="zoom"):
        from_dict(BevConfig, {"zoom": 2}, "sensors.bev")
    with pytest.raises(RuntimeError, match="before reset"):
        BevRenderer().render(Snapshot(0, 0.0, ego_at(), []))
