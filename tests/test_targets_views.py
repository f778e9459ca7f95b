"""Target views: which frames, the BEV warp into the current ego frame, and their errors."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from deepsight.data.clips import open_clip
from deepsight.targets.base import ConfigError
from deepsight.targets.views import (
    PALETTE,
    BevGeometry,
    BevOverride,
    TargetViews,
    ViewConfig,
    ViewError,
    colourise,
    warp_bev,
)
from tests.synthetic_clips import write_clip

GEOM = BevGeometry(meters_per_pixel=0.5, ego_row=64, ego_col=64, size=(128, 128))
RED = (255, 0, 0)


pytestmark = pytest.mark.usefixtures("single_thread")  # tiny tensors: one thread is faster here


def pixel_of(world_xy: tuple[float, float], pose: tuple[float, float, float]) -> tuple[float, float]:
    """Where a world point lies in the BEV around `pose`, by hand: (row, col)."""
    x, y, yaw = pose
    dx, dy = world_xy[0] - x, world_xy[1] - y
    ex = math.cos(yaw) * dx + math.sin(yaw) * dy  # forward
    ey = -math.sin(yaw) * dx + math.cos(yaw) * dy  # right
    return 64 - ex / 0.5, 64 + ey / 0.5


def marker_image(row: float, col: float) -> np.ndarray:
    img = np.zeros((128, 128, 3), np.uint8)
    cv2.circle(img, (round(col), round(row)), 2, RED, -1)
    return img


def centroid(img: np.ndarray) -> tuple[float, float]:
    rows, cols = np.nonzero((img[..., 0] > 128) & (img[..., 1] < 100))
    assert rows.size, "marker vanished"
    return float(rows.mean()), float(cols.mean())


def test_forward_motion_shifts_the_future_frame_up_and_fills_the_rest():
    # the ego drove 10 m straight ahead (theta 0): what it sees at t+k lies 10 m = 20 px
    # further ahead in the frame at t, and the bottom 20 rows have no source
    src = np.full((128, 128, 3), 100, np.uint8)
    src[:, :, 1] = np.arange(128, dtype=np.uint8)[:, None]  # row index in green
    out = warp_bev(src, (10.0, 0.0, 0.0), (0.0, 0.0, 0.0), GEOM, fill=(7, 8, 9))
    assert np.array_equal(out[:108, :, 1], src[20:, :, 1])
    assert (out[109:] == (7, 8, 9)).all()


def test_marker_at_a_known_world_point_lands_where_the_current_ego_sees_it():
    world = (18.0, 7.0)
    pose_t, pose_k = (10.0, 5.0, 0.3), (16.0, 8.5, 0.9)  # moved and turned right by 0.6 rad
    r_k, c_k = pixel_of(world, pose_k)
    r_t, c_t = pixel_of(world, pose_t)
    assert abs(r_k - r_t) > 5 or abs(c_k - c_t) > 5  # the warp has to do real work
    out = warp_bev(marker_image(r_k, c_k), pose_k, pose_t, GEOM, fill=(0, 0, 0))
    r, c = centroid(out)
    # the marker is drawn at the rounded pixel: allow that rounding after the rotation
    assert abs(r - r_t) < 0.8 and abs(c - c_t) < 0.8


def test_pure_rotation_about_the_ego():
    # at t+k the ego faces world +y (turned right by 90 degrees on the spot); a point 10 m
    # ahead of it then is world (0, 10): 10 m to the right of the ego at t
    pose_t, pose_k = (0.0, 0.0, 0.0), (0.0, 0.0, math.pi / 2)
    r_k, c_k = 64 - 20, 64  # 10 m ahead of the ego at t+k
    out = warp_bev(marker_image(r_k, c_k), pose_k, pose_t, GEOM, fill=(0, 0, 0))
    r, c = centroid(out)
    assert abs(r - 64) < 0.6 and abs(c - 84) < 0.6  # 10 m to the right at t


def test_warped_future_matches_the_current_render_of_a_static_scene(tmp_path):
    # an independent renderer draws a static world (no traffic) around each pose: warping
    # frame t+10 into frame t must reproduce frame t where frame t+10 had the content
    clip = open_clip(write_clip(tmp_path, frames=30, seed=3, vehicles=0))
    views = TargetViews(ViewConfig(frames=5, source="bev_semantic", fill=(1, 2, 3)))
    sem_t = clip.image("bev_semantic", 0)
    warped = views.image(clip, 10, 0)
    pose_t, pose_k = views.pose(clip, 0), views.pose(clip, 10)
    assert math.dist(pose_t[:2], pose_k[:2]) > 3  # the ego moved
    have = (warped != (1, 2, 3)).any(-1)
    ego = (sem_t == 4) | (colourise(clip.image("bev_semantic", 10), "x") == PALETTE[4]).all(-1)
    ego |= (warped == PALETTE[4]).all(-1)
    cmp = have & ~ego
    assert cmp.mean() > 0.5  # most of the frame overlaps
    agree = (warped[cmp] == PALETTE[sem_t][cmp]).all(-1).mean()
    assert agree > 0.95, agree  # boundaries differ by a pixel of rasterisation
    assert not have.all()  # some pixels had no source and got the fill colour


def test_views_return_the_configured_frames(tmp_path):
    clip = open_clip(write_clip(tmp_path, frames=30, seed=1))
    five, one = TargetViews(ViewConfig(frames=5)), TargetViews(ViewConfig(frames=1))
    assert five.cfg.offsets == (0, 5, 10, 15, 20) and one.cfg.offsets == (0,)
    assert ViewConfig(frames=1, start=0.5).offsets == (5,) and ViewConfig(frames=2, start=1.5).offsets == (15, 20)
    for bad in ({"frames": 5, "start": 0.5}, {"frames": 1, "start": 0.3}, {"frames": 1, "start": -0.5}):
        with pytest.raises(ConfigError, match="world.start"):
            ViewConfig(**bad)  # past the samples' 2 s future window, or not on the 0.5 s grid
    assert five.pairs(clip, 4) == [(4, -1), (9, 4), (14, 4), (19, 4), (24, 4)]
    imgs = five.load(clip, 4)
    assert imgs.shape == (5, 128, 128, 3) and imgs.dtype == np.uint8
    assert np.array_equal(imgs[0], clip.image("rgb_top_down", 4))  # frame t is already ego-centred
    assert not np.array_equal(imgs[2], clip.image("rgb_top_down", 14))  # future frames are warped
    front = TargetViews(ViewConfig(view="front"))
    f = front.load(clip, 4)
    assert f.shape == (5, 72, 128, 3)
    for k, img in zip((4, 9, 14, 19, 24), f, strict=True):  # perspective frames as they are
        assert np.array_equal(img, clip.image("rgb_front", k))


def test_semantic_source_is_colourised_by_the_fixed_palette(tmp_path):
    clip = open_clip(write_clip(tmp_path, frames=25, seed=2))
    img = TargetViews(ViewConfig(source="bev_semantic", frames=1)).load(clip, 0)[0]
    ids = clip.image("bev_semantic", 0)
    assert np.array_equal(img, PALETTE[ids])
    assert len(np.unique(ids)) >= 4  # road, markings, sidewalk, ego at least
    with pytest.raises(ViewError, match="class ids \\[200\\]"):
        colourise(np.full((4, 4), 200, np.uint8), "somefile.png")


def test_missing_future_frame_names_clip_and_frame(tmp_path):
    clip = open_clip(write_clip(tmp_path, frames=30, seed=0))
    views = TargetViews(ViewConfig(frames=5))
    views.check(clip, 9)  # frames 9..29 exist
    with pytest.raises(ViewError, match=rf"{clip.path.name}: no world target at frame 10: .*10\.\.30.*0\.\.29"):
        views.pairs(clip, 10)
    with pytest.raises(ViewError, match="frame -1"):
        views.load(clip, -1)
    TargetViews(ViewConfig(frames=1)).check(clip, 29)  # one frame needs no future


def test_bev_geometry_from_meta_override_or_a_clear_error(tmp_path):
    path = write_clip(tmp_path, frames=25, seed=0, with_meta=False)
    clip = open_clip(path)
    with pytest.raises(ViewError, match=f"{path.name}: no BEV scale.*world.bev.meters_per_pixel"):
        TargetViews(ViewConfig()).load(clip, 0)
    views = TargetViews(ViewConfig(bev=BevOverride(meters_per_pixel=0.5)))
    assert views.geometry(clip, (128, 128)) == GEOM  # centre by default
    with_meta = TargetViews(ViewConfig()).load(open_clip(write_clip(tmp_path / "m", frames=25, seed=0)), 0)
    assert np.array_equal(views.load(clip, 0), with_meta)
    (path / "meta.json").write_text(json.dumps({"bev": {"size": 128}}))
    with pytest.raises(ViewError, match="meta.json: malformed 'bev'"):
        TargetViews(ViewConfig()).load(open_clip(path), 0)
    (path / "meta.json").write_text(json.dumps({"bev": {"size": 64, "meters_per_pixel": 1, "ego_pixel": [32, 32]}}))
    with pytest.raises(ViewError, match="BEV image is 128x128 px but its BEV geometry says 64x64"):
        TargetViews(ViewConfig()).load(open_clip(path), 0)


def test_missing_pose_key_names_the_annotation(tmp_path):
    import gzip

    path = write_clip(tmp_path, frames=25, seed=0)
    with gzip.open(path / "anno" / "00005.json.gz", "wt") as f:
        json.dump({"x": 0.0, "y": 0.0}, f)
    with pytest.raises(ViewError, match=r"anno/00005.json.gz: missing key 'theta'"):
        TargetViews(ViewConfig()).load(open_clip(path), 0)


def test_theta_offset_enters_the_warp(tmp_path):
    clip = open_clip(write_clip(tmp_path, frames=30, seed=4))
    a = TargetViews(ViewConfig()).image(clip, 10, 0)
    b = TargetViews(ViewConfig(theta_offset=-math.pi / 2)).image(clip, 10, 0)
    assert not np.array_equal(a, b)


@pytest.mark.parametrize("kw, key", [({"frames": 6}, "world.frames"), ({"view": "side"}, "world.view"),
                                     ({"source": "lidar"}, "world.source"), ({"fill": (0, 0)}, "world.fill")])
def test_bad_view_config_names_the_key(kw, key):
    with pytest.raises(ConfigError, match=key):
        ViewConfig(**kw)
