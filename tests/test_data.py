"""Clip reading and sample assembly on a clip in the Bench2Drive layout."""

from __future__ import annotations

import gzip
import shutil

import numpy as np
import pytest

from deepsight.conventions import constant_velocity
from deepsight.data.clips import ClipError, find_clips, open_clip
from deepsight.data.datamodule import DeepSightDataModule, select_keys, split_clips
from deepsight.data.samples import SampleBuilder, SampleKey, index_samples
from deepsight.geometry import to_ego
from tests.clip_fixture import CAMS, arc_pose, write_clip


def test_to_ego_frame():
    # a point 10 m along heading 90 deg (toward +y, i.e. to the right) is straight ahead
    p = to_ego(np.array([0.0, 10.0]), 0.0, 0.0, np.pi / 2)
    assert np.allclose(p, [10.0, 0.0])
    p = to_ego(np.array([1.0, 0.0]), 0.0, 0.0, np.pi / 2)  # +x world is on the ego's left
    assert np.allclose(p, [0.0, -1.0])


def test_sample_waypoints_and_images(tmp_path):
    clip = open_clip(write_clip(tmp_path, frames=60, speed=5.0, yaw_rate=0.1), CAMS)
    assert clip.frames == 60
    keys = index_samples([clip])
    assert keys[0].frame == 20 and keys[-1].frame == 39  # 2 s history, 2 s future
    s = SampleBuilder([clip], CAMS)(SampleKey(0, 25))
    x, y, yaw = arc_pose(25)
    want = to_ego(np.array([arc_pose(25 + 5 * k)[:2] for k in range(1, 5)]), x, y, yaw)
    assert np.allclose(s["waypoints"], want, atol=1e-5)
    assert s["waypoints"][3, 0] == pytest.approx(9.9, abs=0.2)  # ~10 m in 2 s at 5 m/s
    assert s["waypoints"][3, 1] > 0.5  # turning right (positive yaw rate)
    assert np.all(s["past_waypoints"][:, 0] < 0)
    assert s["images"].shape == (6, 84, 140, 3) and s["history"].shape == (4, 84, 140, 3)
    assert abs(int(s["images"][2, 0, 0, 0]) - 80) <= 3  # camera order kept (red = 40 * index)
    # centripetal acceleration points right in the ego frame
    assert s["acceleration"][1] == pytest.approx(0.5, abs=1e-4) and abs(s["acceleration"][0]) < 1e-4
    assert s["target_point"][0] > 10


def test_constant_velocity_baseline():
    cv = constant_velocity(np.array([2.0, 4.0]))
    assert cv.shape == (2, 4, 2) and cv[1, 3, 0] == pytest.approx(8.0) and np.all(cv[..., 1] == 0)


def test_broken_clips_are_reported_not_dropped(tmp_path):
    write_clip(tmp_path, "A_Embedded_Route1_Weather0", frames=45)
    gap = write_clip(tmp_path, "B_Embedded_Route2_Weather0", frames=45)
    (gap / "anno" / "00010.json.gz").unlink()
    short = write_clip(tmp_path, "C_Embedded_Route3_Weather0", frames=45)
    (short / "camera" / "rgb_back" / "00003.jpg").unlink()
    (tmp_path / "D_Embedded_Route4_Weather0.tmp").mkdir()
    scan = find_clips(tmp_path, CAMS)
    assert [c.name for c in scan.clips] == ["A_Embedded_Route1_Weather0"]
    reasons = dict((p.name, r) for p, r in scan.rejected)
    assert "00010.json.gz" in reasons["B_Embedded_Route2_Weather0"]
    assert "44 images for 45" in reasons["C_Embedded_Route3_Weather0"]
    assert "incomplete" in reasons["D_Embedded_Route4_Weather0.tmp"]


def test_bad_annotation_named(tmp_path):
    clip = open_clip(write_clip(tmp_path, frames=45))
    with gzip.open(clip.path / "anno" / "00021.json.gz", "wt") as f:
        f.write('{"x": 1}')
    with pytest.raises(ClipError, match=r"00021\.json\.gz: missing key 'y'"):
        SampleBuilder([clip], CAMS)(SampleKey(0, 21))
    with pytest.raises(ClipError, match="out of range"):
        clip.anno(45)


def test_split_by_clip_and_stratified(tmp_path):
    src = write_clip(tmp_path / "src", frames=45)
    for i in range(10):
        kind = "HardBreakRoute" if i % 2 else "ParkedObstacle"
        shutil.copytree(src, tmp_path / "clips" / f"{kind}_Embedded_Route{i}_Weather0")
    clips = [open_clip(p) for p in sorted((tmp_path / "clips").iterdir())]
    for c in clips:
        c.meta = {}  # scenario from the folder name
    train, val = split_clips(clips, 0.2)
    assert not set(train) & set(val) and len(train) + len(val) == 10
    assert {clips[i].name.split("_")[0] for i in val} == {"HardBreakRoute", "ParkedObstacle"}
    assert split_clips(clips, 0.2) == (train, val)  # deterministic


def test_datamodule_batches_and_keep_filter(tmp_path):
    for i in range(3):
        write_clip(tmp_path, f"ParkedObstacle_Embedded_Route{i}_Weather0", frames=50)
    clips = find_clips(tmp_path, CAMS).clips
    keys, dropped = select_keys(clips, keep=lambda c, f: f % 3 != 0)
    assert dropped == sum(1 for k in index_samples(clips) if k.frame % 3 == 0) and dropped > 0
    assert all(k.frame % 3 for k in keys)
    builder = SampleBuilder(clips, CAMS, load_images=False)
    dm = DeepSightDataModule(clips, keys, builder, collate=list, batch_size=4, val_fraction=0.34)
    batch = next(iter(dm.train_dataloader()))
    assert len(batch) == 4 and "waypoints" in batch[0] and "images" not in batch[0]
    assert dm.val_keys and {k.clip for k in dm.val_keys}.isdisjoint({k.clip for k in dm.train_keys})


def test_speed_dropout_hides_the_ego_motion_of_a_fixed_share_of_training_samples(tmp_path):
    from deepsight.data.samples import motion_dropped

    write_clip(tmp_path, frames=60, yaw_rate=0.1)
    clips = find_clips(tmp_path).clips
    keys = index_samples(clips, 1, history=0)[:30]
    plain = SampleBuilder(clips, CAMS, labels="future", pad_history=True, load_images=False)
    hidden = SampleBuilder(clips, CAMS, labels="future", pad_history=True, load_images=False, speed_dropout=1.0)
    for k in keys[:5]:
        a, b = plain(k), hidden(k)
        assert a["speed"] == 5.0 and b["speed"] == 0.0 and not b["acceleration"].any() and not b["past_waypoints"].any()
        np.testing.assert_array_equal(a["waypoints"], b["waypoints"])  # the labels stay
        np.testing.assert_array_equal(a["target_point"], b["target_point"])
    # a fixed draw per (clip, frame): about p of the frames, the same ones every time
    drawn = [motion_dropped(f"clip{i}", i, 0.5) for i in range(2000)]
    assert 0.45 < np.mean(drawn) < 0.55 and drawn == [motion_dropped(f"clip{i}", i, 0.5) for i in range(2000)]
    half = SampleBuilder(clips, CAMS, labels="future", pad_history=True, load_images=False, speed_dropout=0.5)
    assert [half(k)["speed"] == 0.0 for k in keys] == [motion_dropped(clips[0].name, k.frame, 0.5) for k in keys]
    # the agent's and validation's samples carry no labels and are never changed
    live = SampleBuilder(clips, CAMS, labels="future", pad_history=True, load_images=False, speed_dropout=1.0,
                         with_targets=False)
    assert live(keys[0])["speed"] == 5.0
    with pytest.raises(ValueError, match="speed_dropout"):
        SampleBuilder(clips, CAMS, speed_dropout=1.5)
