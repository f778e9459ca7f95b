"""nuScenes open loop (data=nuscenes): the devkit's tables read without the devkit, the
frame conversion, 6 waypoints at 2 Hz, the command rule, the collision rates of both
conventions on a hand-checked case, named errors, and a few training steps whose record
holds the 1/2/3 s keys (tests/nuscenes_fixture.py writes the sample)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from deepsight.conventions import LEFT, RIGHT, STRAIGHT
from deepsight.data.clips import ClipError, find_clips
from deepsight.data.nuscenes import SPLITS, command_of, select_split
from deepsight.data.samples import SampleBuilder, SampleKey, index_samples
from deepsight.metrics.open_loop import collision_rates
from tests.nuscenes_fixture import FRAMES, write_nuscenes


@pytest.fixture
def scenes(tmp_path):
    return find_clips(write_nuscenes(tmp_path), ("rgb_front",), "nuscenes").clips


def builder(clips, **kw):
    return SampleBuilder(clips, ["rgb_front"], pad_history=True, waypoints=6, **kw)


def test_scenes_are_clips_of_their_keyframes_with_6_waypoints_over_3_s(scenes):
    assert [c.name for c in scenes] == ["scene-0061", "scene-0103", "scene-0553"]
    assert all(c.frames == FRAMES and c.meta["hz"] == 2 for c in scenes)
    keys = index_samples(scenes, 1, history=0, waypoints=6)
    assert len(keys) == 3 * (FRAMES - 6)  # each keyframe with 6 keyframes (3 s) after it
    s = builder(scenes)(SampleKey(1, 0))  # east at 4 m/s, straight: 2 m per 0.5 s
    np.testing.assert_allclose(s["waypoints"], [[2.0 * k, 0.0] for k in range(1, 7)], atol=1e-4)
    assert s["speed"] == pytest.approx(4.0) and s["images"].shape == (1, 36, 64, 3)
    assert s["history"].shape[0] == 4  # keyframes t-1 .. t-4 (padded at the scene start)


def test_a_left_turn_in_nuscenes_is_to_the_left_in_the_workbench(scenes):
    """nuScenes turns counter-clockwise to the left (y north); the workbench's ego frame
    has y to the right, so the turn's waypoints have y < 0 and a left command."""
    left = builder(scenes)(SampleKey(0, 0))
    right = builder(scenes)(SampleKey(2, 0))
    assert left["waypoints"][-1, 1] < -2.0 and right["waypoints"][-1, 1] > 2.0
    assert left["waypoints"][:, 0].min() > 0  # still ahead
    np.testing.assert_allclose(left["waypoints"][:, 1], -right["waypoints"][:, 1], atol=1e-4)  # mirror images
    assert (left["command"], right["command"], builder(scenes)(SampleKey(1, 0))["command"]) == (LEFT, RIGHT, STRAIGHT)
    np.testing.assert_allclose(left["target_point"], [10.0, -10.0], atol=1e-4)  # fixed per command


def test_the_command_rule_is_2_m_of_lateral_offset_at_3_s():
    assert command_of(np.array([20.0, 2.0])) == RIGHT and command_of(np.array([20.0, -2.0])) == LEFT
    assert command_of(np.array([20.0, 1.99])) == STRAIGHT and command_of(np.array([20.0, -1.99])) == STRAIGHT


def test_collision_rates_in_both_conventions_by_hand(scenes):
    """scene-0103 at t = 0: a parked car 12 m ahead, y 3..5 m (right), a pedestrian on the
    path at 13.5 m. A plan 4 m to the right of the recorded path: the protocol's 4.084 m
    ego box (centre 0.5 m ahead) meets the car at steps 4, 5, 6 (2, 2.5, 3 s); the recorded
    path meets the pedestrian at step 6, which ST-P3 leaves out."""
    s = builder(scenes, future_boxes=True)(SampleKey(1, 0))
    boxes = s["future_boxes"]
    assert boxes.ego_size == pytest.approx((4.084, 1.85)) and boxes.ego_offset == 0.5
    gt = s["waypoints"][None]
    pred = gt + np.array([0.0, 4.0], dtype=np.float32)
    r = collision_rates(pred, gt, [boxes])
    assert (r["col_1s"], r["col_2s"], r["col_3s"]) == (0.0, 1.0, 1.0)  # UniAD: vehicles, at the step
    assert (r["col_stp3_1s"], r["col_stp3_2s"], r["col_stp3_3s"]) == (0.0, 0.25, 0.4)  # 2 of steps 1-5
    assert r["col_gt_steps"] == 1.0


def test_a_missing_table_or_image_is_named(tmp_path):
    tables = write_nuscenes(tmp_path)
    image = next((tmp_path / "samples" / "CAM_BACK").glob("scene-0103__*.jpg"))
    image.unlink()
    scan = find_clips(tables, ("rgb_front", "rgb_back"), "nuscenes")
    assert [c.name for c in scan.clips] == ["scene-0061", "scene-0553"]
    assert str(image) in scan.rejected[0][1]
    (tables / "ego_pose.json").unlink()
    with pytest.raises(ClipError, match="ego_pose.json: missing nuScenes table"):
        find_clips(tables, (), "nuscenes")


def test_the_mini_split_names_its_absent_scenes(scenes):
    from deepsight.data.clips import ClipScan

    with pytest.raises(ClipError, match="scene-0655"):
        select_split(ClipScan(scenes, []), "mini_train")
    assert set(SPLITS["mini_train"]) & set(SPLITS["mini_val"]) == set()


def test_the_devkit_splits_are_the_official_lists():
    """nuscenes-devkit 1.2.0's splits.py: 700 train and 150 val scenes of v1.0-trainval,
    disjoint; mini_val inside val and, as in the devkit, two mini_train scenes in val too."""
    train, val = SPLITS["train"], SPLITS["val"]
    assert (len(train), len(set(train)), len(val), len(set(val))) == (700, 700, 150, 150)
    assert set(train) & set(val) == set()
    assert all(len(n) == 10 and n.startswith("scene-") and n[6:].isdigit() for n in (*train, *val))
    assert set(SPLITS["mini_val"]) <= set(val)
    assert set(SPLITS["mini_train"]) - set(train) == set(SPLITS["mini_train"]) & set(val) == {"scene-0553", "scene-0796"}
    assert {"scene-0001", "scene-1110"} <= set(train) and {"scene-0003", "scene-1073"} <= set(val)


def test_a_protocol_split_fixes_the_validation_scenes():
    """data.split=mini reads both mini lists and marks the mini_val scenes as validation;
    split_clips then follows those roles whatever data.val_fraction says."""
    from pathlib import Path

    from deepsight.data.clips import Clip, ClipScan
    from deepsight.data.datamodule import split_clips

    names = sorted([*SPLITS["mini_train"], *SPLITS["mini_val"], "scene-0001"])
    scan = select_split(ClipScan([Clip(Path("v1.0-mini") / n, 40) for n in names], []), "mini")
    clips = scan.clips
    assert [c.name for c in clips] == sorted([*SPLITS["mini_train"], *SPLITS["mini_val"]])  # scene-0001: not listed
    for fraction in (0.0, 0.15, 0.9):
        train, val = split_clips(clips, fraction)
        assert [clips[i].name for i in val] == ["scene-0103", "scene-0916"]
        assert sorted(clips[i].name for i in train) == sorted(SPLITS["mini_train"])
    clips[0].meta["split"] = "test"
    with pytest.raises(ValueError, match=r"'test'.*scene-0061"):
        split_clips(clips, 0.15)
    with pytest.raises(ClipError, match=r"data.split=trainval: 849 of its 850 scenes are not in .* and 839 more"):
        select_split(ClipScan([Clip(Path("v") / "scene-0001", 40)], []), "trainval")


def test_data_split_names_the_lists_it_accepts(tmp_path):
    from deepsight.config import ConfigError
    from deepsight.prepare import prepare
    from tests.test_train import compose_train

    write_nuscenes(tmp_path)
    cfg = compose_train(["+ablation=nuscenes_vlm", "size=smoke", f"data.root={tmp_path}", "data.split=official"])
    with pytest.raises(ConfigError, match=r"data.split='official'.*'trainval', 'mini'"):
        prepare(cfg)


def test_waypoint_counts_must_agree_before_training(tmp_path):
    from deepsight.config import ConfigError
    from deepsight.prepare import prepare
    from tests.test_train import compose_train

    write_nuscenes(tmp_path)
    cfg = compose_train(["+ablation=baseline", "size=smoke", "data=nuscenes", f"data.root={tmp_path}"])
    with pytest.raises(ConfigError, match="data.waypoints=6 but actions.waypoints=4"):
        prepare(cfg, progress=False)


def test_data_nuscenes_trains_and_records_the_3_s_metrics(tmp_path):
    """`python -m deepsight.train +ablation=nuscenes_vlm data.root=<tmp>` (the table's plain
    VLM row: data=nuscenes, 6 waypoints, world=none, cot=off) at size=smoke."""
    from deepsight.model.config import prompt_text
    from deepsight.train import train
    from tests.test_train import compose_train

    write_nuscenes(tmp_path / "nuscenes")
    cfg = compose_train(["+ablation=nuscenes_vlm", "size=smoke", f"data.root={tmp_path / 'nuscenes'}",
                         "data.stride=1", f"paths.cache={tmp_path / 'cache'}",
                         f"paths.runs={tmp_path}", "logger=csv", "threads=1"])
    rec = train(cfg, run_dir=tmp_path / "run")
    assert rec["status"] == "finished" and rec["global_step"] == 4
    assert rec["data"]["clips"] == 3 and rec["data"]["train_samples"] + rec["data"]["val_samples"] == 18
    m = json.loads((tmp_path / "run" / "results.json").read_text())["metrics"]
    for t in ("1s", "2s", "3s"):
        for key in (f"val/l2_{t}", f"val/l2_stp3_{t}", f"val/col_{t}", f"val/col_stp3_{t}"):
            assert key in m, key
    for key in ("val/l2_avg_3s", "val/l2_stp3_avg_3s", "val/col_avg_3s", "val/col_stp3_avg_3s"):
        assert key in m, key
    assert m["val/decode_failures"] >= 0 and m["val/samples"] == rec["data"]["val_samples"]
    from deepsight.model.config import DeepSightConfig

    assert "plan 6 waypoints" in prompt_text(DeepSightConfig.from_dict({"actions": {"waypoints": 6}}))
    assert "plan 4 waypoints" in prompt_text(DeepSightConfig.from_dict({}))


@pytest.fixture
def chat_url(monkeypatch):
    """A local OpenAI-compatible chat server (tests.test_cot_chat.FakeChat) for the CoT."""
    from tests.test_cot_chat import FakeChat

    for var in ("NO_PROXY", "no_proxy"):
        monkeypatch.setenv(var, "127.0.0.1,localhost")
    monkeypatch.delenv("DEEPSIGHT_COT_API_KEY", raising=False)
    server = FakeChat()
    yield server.url
    server.close()


@pytest.mark.parametrize("row", ["nuscenes_fsdrive", "nuscenes_full"])
def test_world_model_rows_train_on_keyframe_targets(tmp_path, row, chat_url):
    """The table's world-model rows at size=smoke: five target frames one keyframe (0.5 s)
    apart, BEV drawn from the boxes (nuScenes has no top-down camera), the target encoder
    pretrained on the scenes themselves; DeepSight's CoT from the chat annotator."""
    from deepsight.targets.views import TargetViews, ViewConfig
    from deepsight.train import train
    from tests.test_train import compose_train

    root = tmp_path / "nuscenes"
    write_nuscenes(root)
    cfg = compose_train([f"+ablation={row}", "size=smoke", f"data.root={root}", "data.stride=1",
                         f"paths.cache={tmp_path / 'cache'}", f"paths.runs={tmp_path}", "logger=csv", "threads=1",
                         f"cot.chat.url={chat_url}", "cot.chat.api_key_env=null"])
    assert cfg.name == row and cfg.world.source == "annotations" and cfg.cot.enabled == (row == "nuscenes_full")
    rec = train(cfg, run_dir=tmp_path / "run")
    assert rec["status"] == "finished" and rec["global_step"] == 4
    assert "computed 18 samples (90 images) in 3 clips" in rec["data"]["world_targets"]
    cot = rec["data"]["cot"]
    assert (cot is None) if row == "nuscenes_fsdrive" else (cot["annotated"] == 18 and cot["annotator_errors"] == {})
    assert np.isfinite(json.loads((tmp_path / "run" / "results.json").read_text())["metrics"]["val/loss_world"])
    scene = find_clips(root / "v1.0-mini", fmt="nuscenes").clips[1]
    views = TargetViews(ViewConfig(frames=5, source="annotations", clip_format="nuscenes"))
    assert views.pairs(scene, 2) == [(2, -1), (3, 2), (4, 2), (5, 2), (6, 2)]  # keyframes t .. t + 2 s
    from deepsight.conventions import EGO_CLASS, OBSTACLE, VEHICLE, WALKER_CLASS

    ids = views.annotation_ids(scene, 0, 0)  # scene-0103's start, 0.5 m/px, ego at (64, 64), x up, y right
    assert ids[64, 64] == EGO_CLASS and ids[40, 72] == VEHICLE and ids[37, 64] == WALKER_CLASS  # 12 m / 4 m right; 13.5 m
    barrier = find_clips(root / "v1.0-mini", fmt="nuscenes").clips[0]  # scene-0061, north: 3 m ahead, 5 m right
    assert views.annotation_ids(barrier, 0, 0)[58, 74] == OBSTACLE
    with pytest.raises(Exception, match=r"frames 8\.\.12 \(t \+ 2\.0 s\) but the clip has frames 0\.\.11"):
        views.check(scene, 8)


def test_a_top_down_world_target_on_nuscenes_is_refused_naming_the_way(tmp_path):
    from deepsight.config import ConfigError
    from deepsight.prepare import prepare
    from tests.test_train import compose_train

    write_nuscenes(tmp_path)
    cfg = compose_train(["+ablation=nuscenes_full", "size=smoke", f"data.root={tmp_path}",
                         f"paths.cache={tmp_path / 'c'}", "world.source=rgb_top_down"])
    with pytest.raises(ConfigError, match="no top-down camera.*world.source=annotations"):
        prepare(cfg, progress=False)


def test_vision_cache_keys_a_scene_on_its_own_records(tmp_path):
    """A nuScenes scene has no folder of its own: its cached features key on its records,
    so two scenes (or one changed scene) never share a cache version."""
    from deepsight.data.vision_cache import clip_version

    write_nuscenes(tmp_path)
    scenes = find_clips(tmp_path / "v1.0-mini", fmt="nuscenes").clips
    versions = [clip_version(s) for s in scenes]
    assert versions == [s.fingerprint()[:12] for s in scenes] and len(set(versions)) == len(scenes)
