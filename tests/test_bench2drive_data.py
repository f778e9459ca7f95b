"""Reading a downloaded Bench2Drive set exactly as Bench2Drive writes it
(deepsight.data.bench2drive, data=bench2drive): the compass turned into yaw, the quirks of
real clips handled and counted, the split file, bad frames, annotation-drawn BEV targets,
and a few training steps on clips written in the real format (tests/b2d_clip_fixture.py)."""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from deepsight.conventions import EGO_CLASS, LIGHT_RED, UNLABELED
from deepsight.conventions import VEHICLE as BEV_VEHICLE
from deepsight.data.bench2drive import Bench2DriveClip, audit_clips, to_workbench, usable_frames
from deepsight.data.clips import (
    ClipError,
    clips_fingerprint,
    folder_fingerprint,
    open_clip,
    read_anno,
)
from deepsight.data.config import DataConfig
from deepsight.data.datamodule import select_keys
from deepsight.data.samples import SampleBuilder, SampleKey
from deepsight.geometry import compass_to_yaw, to_ego
from deepsight.metrics.open_loop import VEHICLE, WALKER
from deepsight.prepare import load_clips
from deepsight.targets.views import PALETTE, TargetViews, ViewConfig
from tests.b2d_clip_fixture import CAMS, EGO_EXTENT, NAME, PARKED, ego_pose, write_b2d_clip
from tests.conftest import shared_path

pytestmark = pytest.mark.usefixtures("single_thread")


def b2d(path: Path, cameras: tuple[str, ...] = ()) -> Bench2DriveClip:
    clip = open_clip(path, cameras, fmt="bench2drive")
    assert isinstance(clip, Bench2DriveClip)
    return clip


def builder(clips, **kw) -> SampleBuilder:
    return SampleBuilder(clips, CAMS, labels="future", pad_history=True, load_images=False, **kw)


def data_config(root: Path, **kw) -> DataConfig:
    return DataConfig(clips=str(root), format="bench2drive", labels="future", collect_if_missing=False, **kw)


def test_compass_to_yaw_from_first_principles():
    # CARLA's world: x east, y south (left-handed, z up); the compass: 0 = north = -y, clockwise
    for compass, (dx, dy) in [(0.0, (0, -1)), (math.pi / 2, (1, 0)), (math.pi, (0, 1)), (3 * math.pi / 2, (-1, 0))]:
        yaw = compass_to_yaw(compass)
        assert (math.cos(yaw), math.sin(yaw)) == pytest.approx((dx, dy), abs=1e-12), compass
    # facing north: 10 m north is straight ahead, 10 m east is on the right (ego y > 0)
    a = to_workbench({"x": 5.0, "y": 5.0, "theta": 0.0, "bounding_boxes": [{"class": "ego_vehicle"}]}, 0.0, {})
    assert a["compass"] == 0.0
    assert to_ego(np.array([5.0, -5.0]), a["x"], a["y"], a["theta"]) == pytest.approx([10.0, 0.0], abs=1e-12)
    assert to_ego(np.array([15.0, 5.0]), a["x"], a["y"], a["theta"]) == pytest.approx([0.0, 10.0], abs=1e-12)


def test_a_car_driving_north_has_its_waypoints_straight_ahead(tmp_path):
    clip = b2d(write_b2d_clip(tmp_path, turn_at=None, nan_frames=(), images=False))
    b = builder([clip])
    assert b.pose(clip, 5)[2] == pytest.approx(-math.pi / 2)
    s = b(SampleKey(0, 5))
    # 10 Hz frames, every 5th one: waypoints 0.5 s apart, 2 m apart at 4 m/s, along ego x
    np.testing.assert_allclose(s["waypoints"], [[2, 0], [4, 0], [6, 0], [8, 0]], atol=1e-9)
    np.testing.assert_allclose(s["past_waypoints"], [[-2, 0], [-2, 0], [-2, 0], [-2, 0]], atol=1e-9)  # padded at frame 0
    np.testing.assert_allclose(s["target_point"], [12, 0], atol=1e-6)  # the route point 3 s ahead
    assert s["speed"] == 4.0 and np.allclose(s["acceleration"], 0)
    # samples every data.stride = 5 frames (0.5 s), from frame 0 (padded history) to 2 s before the end
    assert [k.frame for k in select_keys([clip], DataConfig().stride, pad_history=True)[0]] == [0, 5, 10]


def test_a_right_turn_gives_waypoints_to_the_right(tmp_path):
    clip = b2d(write_b2d_clip(tmp_path, images=False))
    s = builder([clip])(SampleKey(0, 10))  # the turn starts at frame 10
    x, y, yaw = ego_pose(10)
    want = to_ego(np.array([ego_pose(10 + 5 * k)[:2] for k in range(1, 5)]), x, y, yaw)
    np.testing.assert_allclose(s["waypoints"], want, atol=1e-5)
    assert np.all(s["waypoints"][:, 0] > 0) and np.all(s["waypoints"][:, 1] > 0)  # ahead, to the right
    assert np.all(np.diff(s["waypoints"][:, 1]) > 0)
    # the centripetal acceleration (world frame in the annotation) points right in the ego frame
    assert builder([clip], with_targets=False)(SampleKey(0, 11))["acceleration"] == pytest.approx([0.0, 4.0 * 0.4],
                                                                                                   abs=1e-6)
    assert clip.anno(20)["theta"] == pytest.approx(ego_pose(20)[2], abs=1e-9)


def test_a_nan_compass_takes_the_previous_heading_and_is_counted(tmp_path):
    clip = b2d(write_b2d_clip(tmp_path, nan_frames=(0, 7, 12), images=False))
    assert math.isnan(read_anno(clip.path / "anno" / "00012.json.gz")["theta"])  # as Bench2Drive writes it
    assert clip.scanned().nan_compass == [0, 7, 12]
    yaw = [clip.anno(f)["theta"] for f in range(31)]
    assert yaw[0] == yaw[1] == pytest.approx(-math.pi / 2)  # before the first valid frame: the spawn heading
    assert yaw[7] == yaw[6] == pytest.approx(-math.pi / 2)
    assert yaw[12] == yaw[11] == pytest.approx(ego_pose(11)[2])  # the previous valid frame's, not a guess
    _, rejected, report = audit_clips([clip])
    assert report.nan_compass == 3 and not rejected and "compass NaN on 3 frames" in report.format()
    # a clip whose compass is never valid has no heading: rejected, with why
    never = b2d(write_b2d_clip(tmp_path, "HardBreakRoute_Town01_Route9_Weather1", nan_frames=tuple(range(31)),
                               images=False))
    kept, rejected, _ = audit_clips([never])
    assert not kept and "no frame has a finite compass" in rejected[0][1]


def test_the_ego_box_is_never_an_obstacle_and_parked_cars_stand_still(tmp_path):
    clip = b2d(write_b2d_clip(tmp_path, images=False))
    s = builder([clip], future_boxes=True)(SampleKey(0, 0))
    fb = s["future_boxes"]
    assert fb.ego_size == pytest.approx((2 * EGO_EXTENT[0], 2 * EGO_EXTENT[1]))  # element 0, read as the ego
    for k, (corners, kinds) in enumerate(zip(fb.corners, fb.kinds, strict=True)):
        # the parked car, the lead car and the walker; the ego is not one, lights and signs are no obstacles
        assert kinds.tolist() == [VEHICLE, VEHICLE, WALKER]
        centres = corners.mean(axis=1)
        assert np.linalg.norm(centres - s["waypoints"][k], axis=1).min() > 5.0  # nothing where the ego will be
    raw = read_anno(clip.path / "anno" / "00001.json.gz")["bounding_boxes"][1]
    assert raw["state"] == "static" and raw["speed"] == 3.7 and raw["location"][0] == pytest.approx(PARKED[0] + 0.02)
    parked = clip.anno(1)["bounding_boxes"][1]
    assert parked["speed"] == 0.0 and parked["location"][0] == pytest.approx(PARKED[0])  # held at frame 0's pose
    assert clip.scanned().static_vehicles == 1 and clip.scanned().static_moved == 0  # 2 cm of jitter
    # a frame whose first box is not the ego is a bad frame, named
    path = clip.path / "anno" / "00003.json.gz"
    a = read_anno(path)
    a["bounding_boxes"] = a["bounding_boxes"][::-1]
    with gzip.open(path, "wt") as f:
        json.dump(a, f)
    again = b2d(clip.path)
    assert "bounding_boxes[0] is 'traffic_sign', not the 'ego_vehicle'" in again.scanned().bad_frames[3]
    with pytest.raises(ClipError, match=rf"{NAME}: frame 00003: anno/00003.json.gz: bounding_boxes\[0\]"):
        again.anno(3)


def test_the_split_file_selects_clips_and_names_every_missing_one(tmp_path):
    root = tmp_path / "v1"
    names = [f"{s}_Town0{i}_Route{i}_Weather{i}" for i, s in enumerate(["Accident", "HardBreakRoute", "ParkingExit"])]
    for n in names:
        write_b2d_clip(root, n, frames=22)
    mini = tmp_path / "mini.txt"
    mini.write_text(f"# two of ours, two absent\n{names[0]}\nv1/{names[1]}\n\nYieldToEmergencyVehicle_Town04_Route8_Weather8\n"
                    "InvadingTurn_Town02_Route9_Weather9\n")
    data = data_config(root, split_file=str(mini))
    with pytest.raises(ClipError, match="2 of its 4 clips are not in .*v1: YieldToEmergencyVehicle_Town04_Route8_Weather8, "
                                        "InvadingTurn_Town02_Route9_Weather9"):
        load_clips(data)
    stats: dict = {}
    clips, rejected = load_clips(dataclasses.replace(data, skip_missing_clips=True), stats=stats)
    assert [c.name for c in clips] == names[:2] and not rejected
    assert stats["split"]["listed"] == 4 and stats["split"]["unlisted"] == 1 and len(stats["split"]["missing"]) == 2
    assert stats["bench2drive"].clips == 2 and stats["bench2drive"].nan_compass == 2
    # the run's data fingerprint is of the listed clips, as prepare reads them
    assert folder_fingerprint(root, "bench2drive", mini) == clips_fingerprint(clips)
    # Bench2Drive's own split JSON: every list it has (the workbench makes its own validation split)
    split = tmp_path / "bench2drive_base_train_val_split.json"
    split.write_text(json.dumps({"train": [f"v1/{names[0]}"], "val": [f"v1/{names[2]}"]}))
    clips, _ = load_clips(dataclasses.replace(data, split_file=str(split)))
    assert [c.name for c in clips] == [names[0], names[2]]


def test_a_corrupt_frame_is_an_error_naming_clip_and_frame_or_skipped_and_counted(tmp_path):
    root = tmp_path / "v1"
    clip_dir = write_b2d_clip(root)
    jpeg = clip_dir / "camera" / "rgb_front_left" / "00012.jpg"
    jpeg.write_bytes(jpeg.read_bytes()[:5000])  # an interrupted download: decodes, partly grey, without an error
    (clip_dir / "anno" / "00020.json.gz").write_bytes(b"\x1f\x8b not really gzip")
    (clip_dir / "anno" / "00025.json.gz").unlink()
    data = data_config(root)
    with pytest.raises(ClipError) as e:
        load_clips(data)
    msg = str(e.value)
    assert f"{NAME}: frame 00012: camera/rgb_front_left/00012.jpg: truncated JPEG (no end marker)" in msg
    assert f"{NAME}: frame 00020: anno/00020.json.gz: unreadable" in msg
    assert f"{NAME}: frame 00025: anno/00025.json.gz: missing" in msg and "data.skip_bad_frames=true" in msg
    stats: dict = {}
    clips, rejected = load_clips(dataclasses.replace(data, skip_bad_frames=True), stats=stats)
    assert len(clips) == 1 and not rejected  # the clip stays; its bad frames are known
    assert [(c, f) for c, f, _ in stats["bench2drive"].bad_frames] == [(NAME, 12), (NAME, 20), (NAME, 25)]
    keys, skipped = select_keys(clips, 1, usable_frames(True), pad_history=True)
    # every sample frame t in 0..10 needs t-20 .. t+20 in steps of 5: 12 spoils t = 2, 7; 20 and 25: t = 0, 5, 10
    assert sorted(k.frame for k in keys) == [1, 3, 4, 6, 8, 9] and skipped == 5
    with pytest.raises(ClipError, match=rf"{NAME}: frame 00012: camera/rgb_front_left"):
        clips[0].image("rgb_front_left", 12)


def test_annotation_bev_targets_draw_the_boxes_in_bev_classes(tmp_path):
    clip = b2d(write_b2d_clip(tmp_path, turn_at=None, images=False))
    views = TargetViews(ViewConfig(source="annotations", clip_format="bench2drive"))
    ids = views.annotation_ids(clip, 0, 0)  # 128 x 128 at 0.5 m/px, ego at (64, 64), ego x up
    assert ids.shape == (128, 128) and ids[64, 64] == EGO_CLASS
    assert ids[64 - 30, 64] == BEV_VEHICLE  # the lead car, 15 m ahead
    assert ids[64 - 40, 64 + 7] == BEV_VEHICLE  # the parked car, 20 m ahead and 3.5 m to the right
    assert ids[64 - 60, 64 + 10] == LIGHT_RED  # the red light, 30 m ahead and 5 m to the right
    assert ids[58, 64] == UNLABELED  # 3 m ahead: not yet the ego
    later = views.annotation_ids(clip, 5, 0)  # frame 5's boxes seen from frame 0's ego (2 m further on)
    assert later[58, 64] == EGO_CLASS
    img = views.image(clip, 5, 0)
    assert img.shape == (128, 128, 3) and (img == PALETTE[later]).all()
    assert "clip_format" not in ViewConfig().settings()  # the embedded cache keys stay as they were
    assert views.cfg.folders == () and ViewConfig().folders == ("rgb_top_down",)


def test_the_written_clip_holds_to_the_bench2drive_contract(tmp_path):
    tool = shared_path("tools", "b2d_contract.py")
    clip = write_b2d_clip(tmp_path)
    r = subprocess.run([sys.executable, str(tool), "clip", str(clip)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_data_bench2drive_trains_a_few_steps(tmp_path):
    """`python -m deepsight.train data=bench2drive data.clips=<folder>` (composed and run in
    process as tests/test_train.py does) at size=smoke, with a corrupt JPEG skipped."""
    from deepsight.train import train
    from tests.test_train import compose_train

    root = tmp_path / "v1"
    write_b2d_clip(root)
    other = write_b2d_clip(root, "ParkingExit_Town05_Route77_Weather2", nan_frames=(0,), turn_at=None)
    (other / "camera" / "rgb_back" / "00024.jpg").write_bytes(b"\xff\xd8 cut short")
    cfg = compose_train(["+ablation=baseline", "size=smoke", "data=bench2drive", f"data.clips={root}",
                         "data.skip_bad_frames=true", f"paths.cache={tmp_path / 'cache'}", f"paths.runs={tmp_path}",
                         "logger=csv", "threads=1"])
    assert cfg.data.format == "bench2drive" and cfg.data.theta_offset == 0.0 and cfg.data.labels == "future"
    rec = train(cfg, run_dir=tmp_path / "run")
    assert rec["status"] == "finished" and rec["global_step"] == 4
    b = rec["data"]["bench2drive"]
    assert b["clips"] == 2 and b["nan_compass"] == 2 and b["static_vehicles"] == 2
    assert b["bad_frames"] == [["ParkingExit_Town05_Route77_Weather2", 24, "camera/rgb_back/00024.jpg: truncated JPEG "
                                "(no end marker)"]]
    assert b["samples_skipped"] == 1  # smoke's stride 4: t = 0, 4, 8 per clip; t = 4 needs frame 24
    assert rec["data"]["train_samples"] + rec["data"]["val_samples"] == 5
    saved = json.loads((tmp_path / "run" / "results.json").read_text())
    assert saved["data"]["bench2drive"] == b and saved["config"]["data"]["format"] == "bench2drive"


def test_world_targets_drawn_from_the_annotations_train(tmp_path):
    """world.source=annotations: the target encoder pretrains on, and the world targets are,
    BEV class maps drawn from Bench2Drive boxes (no top-down camera read)."""
    from deepsight.train import train
    from tests.test_train import compose_train

    root = tmp_path / "v1"
    write_b2d_clip(root)
    write_b2d_clip(root, "ParkingExit_Town05_Route77_Weather2", turn_at=None)
    cfg = compose_train(["+ablation=vae_one", "cot=off", "size=smoke", "data=bench2drive", f"data.clips={root}",
                         "world.source=annotations", f"world.encoder.pretrain.clips={root}",
                         f"paths.cache={tmp_path / 'cache'}", f"paths.runs={tmp_path}", "logger=csv", "threads=1"])
    rec = train(cfg, run_dir=tmp_path / "run")
    assert rec["status"] == "finished" and "val/loss_world" in rec["metrics"]
    assert "computed 6 samples" in rec["data"]["world_targets"]
