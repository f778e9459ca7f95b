"""Clip collection with the real world and expert: clips, contract, resumability, failures."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from omegaconf import OmegaConf, open_dict

from deepsight.data.clips import folder_fingerprint, read_anno
from deepsight.sim.clip_writer import FOLDERS, is_complete
from deepsight.sim.collect import (
    HISTORY_FILE,
    SUMMARY_FILE,
    _overrides,
    _round_robin,
    collect,
    collect_clips,
    compose_config,
)
from deepsight.sim.routes import RouteSpec, load_routes
from tests.conftest import shared_path

STEPS = 12  # frames per clip in these tests (the step cap keeps them short)


def small(tmp: Path, **kw) -> dict:
    return {"routes": "train", "out": str(tmp), "workers": 1, "max_routes": 2, "max_steps": STEPS} | kw


@pytest.fixture(scope="module")
def collected(tmp_path_factory) -> tuple[Path, object]:
    out = tmp_path_factory.mktemp("clips")
    return out, collect(small(out))


def test_round_robin_covers_types_first():
    rs = [RouteSpec(i, s, i) for i, s in enumerate("AAABBC")]
    assert [r.scenario for r in _round_robin(rs)] == list("ABCABA")
    assert [r.id for r in _round_robin(rs)] == [0, 3, 5, 1, 4, 2]


def test_overrides_from_a_mapping():
    assert _overrides({"routes": "train", "workers": 2, "max_routes": None, "sensors": {"width": 56},
                       "x": [1, 2]}) == ["routes=train", "workers=2", "max_routes=null", "sensors.width=56", "x=[1,2]"]


def test_config_composes(tmp_path: Path):
    cfg = compose_config(["workers=1", f"out={tmp_path}"])
    assert cfg.workers == 1 and cfg.out == str(tmp_path) and cfg.sensors.width == 140
    assert cfg.max_routes is None and "paths" in cfg and cfg.routes


def test_clips_are_written(collected):
    out, summary = collected
    assert summary.written == 2 and summary.skipped == 0 and summary.failed == []
    assert summary.frames_written == 2 * STEPS
    clips = sorted(p for p in out.iterdir() if p.is_dir())
    assert len(clips) == 2 and all(is_complete(c) for c in clips)
    assert len({c.name.split("_Embedded_")[0] for c in clips}) == 2  # two scenario types
    for c in clips:
        meta = json.loads((c / "meta.json").read_text())
        assert meta["frames"] == STEPS and meta["truncated"] is True
        assert c.name == f"{meta['scenario']}_Embedded_Route{meta['route_id']}_Weather{meta['weather_id']}"
    on_disk = json.loads((out / SUMMARY_FILE).read_text())
    assert on_disk["written"] == 2 and sum(p["written"] for p in on_disk["per_scenario"].values()) == 2
    assert on_disk["bytes_written"] == sum(f.stat().st_size for c in clips for f in c.rglob("*") if f.is_file())
    history = [json.loads(x) for x in (out / HISTORY_FILE).read_text().splitlines()]
    assert len(history) == 1 and history[0]["written"] == 2 and history[0]["finished"]


def test_a_second_collection_keeps_the_first_ones_record(collected, tmp_path: Path):
    """Collecting again into the same folder (a DAgger round, a collection beside another)
    rewrites collect_summary.json but appends to the history: the first record stays."""
    out = tmp_path / "clips"
    shutil.copytree(collected[0], out)  # the shared fixture's folder stays as it was
    again = collect(compose_config([f"out={out}", "workers=1", "max_routes=2", f"max_steps={STEPS}"]))
    assert again.written == 0 and again.skipped == 2
    history = [json.loads(x) for x in (out / HISTORY_FILE).read_text().splitlines()]
    assert [(h["written"], h["skipped"]) for h in history] == [(2, 0), (0, 2)]
    assert json.loads((out / SUMMARY_FILE).read_text())["skipped"] == 2


def test_clip_content(collected):
    out, _ = collected
    clip = sorted(p for p in out.iterdir() if p.is_dir())[0]
    first, last = read_anno(clip / "anno" / "00000.json.gz"), read_anno(clip / "anno" / f"{STEPS - 1:05d}.json.gz")
    for rec in (first, last):
        assert rec["bounding_boxes"][0]["class"] == "ego_vehicle"
        assert set(rec["sensors"]) == {"CAM_FRONT", "CAM_FRONT_LEFT", "CAM_FRONT_RIGHT", "CAM_BACK",
                                       "CAM_BACK_LEFT", "CAM_BACK_RIGHT"}
        assert rec["scene_labels"]["expert_action"] and rec["scene_labels"]["scenario"] == clip.name.split("_")[0]
        assert 0.0 <= rec["throttle"] <= 1.0 and 0.0 <= rec["brake"] <= 1.0
    # The ego moves along the route between the first and the last frame.
    assert np.hypot(last["x"] - first["x"], last["y"] - first["y"]) > 0.5
    for name, folder in FOLDERS.items():
        ext = "png" if name == "bev_semantic" else "jpg"
        img = cv2.imread(str(clip / "camera" / folder / f"00005.{ext}"), cv2.IMREAD_UNCHANGED)
        assert img.shape == ({"bev_semantic": (128, 128), "rgb_top_down": (128, 128, 3)}.get(name, (84, 140, 3)))
    sem = cv2.imread(str(clip / "camera" / "bev_semantic" / "00005.png"), cv2.IMREAD_UNCHANGED)
    assert sem[64, 64] == 4 and (sem == 1).any()  # the ego on a road


def test_contract_checker_passes(collected):
    tool = shared_path("tools", "b2d_contract.py")
    out, _ = collected
    for clip in sorted(p for p in out.iterdir() if p.is_dir()):
        r = subprocess.run([sys.executable, str(tool), "clip", str(clip)], capture_output=True, text=True)
        assert r.returncode == 0, r.stdout + r.stderr


def test_second_run_skips_finished_clips(collected):
    out, _ = collected
    again = collect(small(out))
    assert again.written == 0 and again.skipped == 2 and again.frames_skipped == 2 * STEPS
    # An interrupted clip (no meta.json: never renamed) is not counted as finished.
    clip = sorted(p for p in out.iterdir() if p.is_dir())[0]
    broken = out / f".{clip.name}.tmp"
    clip.rename(broken)
    (broken / "meta.json").unlink()
    third = collect(small(out))
    assert third.written == 1 and third.skipped == 1 and is_complete(clip) and not broken.exists()


def test_a_clip_collected_otherwise_is_not_resumed(collected):
    out, _ = collected
    metas = {p: p.read_bytes() for p in out.glob("*/meta.json")}
    # the expert's clean clips are there; a DART collection into the same folder must not count them as done
    noisy = collect(small(out, noise={"enabled": True}))
    assert noisy.written == 0 and noisy.skipped == 0 and len(noisy.failed) == 2
    assert all("collected with {'noise': None}" in f["error"] and "give another out=" in f["error"]
               for f in noisy.failed)
    assert {p: p.read_bytes() for p in out.glob("*/meta.json")} == metas  # nothing rewritten or removed


def test_collection_is_deterministic(collected, tmp_path: Path):
    out, _ = collected
    collect_clips(**small(tmp_path, max_routes=1))  # the keyword form training uses
    (clip,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    ref = out / clip.name
    for k in (0, STEPS - 1):
        assert read_anno(clip / "anno" / f"{k:05d}.json.gz") == read_anno(ref / "anno" / f"{k:05d}.json.gz")
    for folder in ("rgb_front", "rgb_back_right", "rgb_top_down"):
        assert (clip / "camera" / folder / "00007.jpg").read_bytes() == (ref / "camera" / folder / "00007.jpg").read_bytes()


def test_a_finished_clip_is_the_same_bytes_on_any_run(tmp_path: Path):
    # a whole route (its result record goes into meta.json) collected twice: the data
    # fingerprint a run records must not carry the collection's wall time
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        assert collect_clips(**small(out, max_routes=1, max_steps=None)).written == 1
    (meta_a,), (meta_b,) = a.glob("*/meta.json"), b.glob("*/meta.json")
    record = json.loads(meta_a.read_text())["record"]
    assert record["status"] in ("Completed", "Perfect") and "duration_game" in record["meta"]
    assert "duration_system" not in record["meta"]
    assert meta_a.read_bytes() == meta_b.read_bytes()
    assert folder_fingerprint(a) == folder_fingerprint(b) is not None


def test_a_failing_route_is_reported(tmp_path: Path):
    cfg = compose_config([f"out={tmp_path}", "workers=1", "max_routes=2", f"max_steps={STEPS}"])
    first = _round_robin(load_routes(cfg.routes))[0]
    with open_dict(cfg):
        cfg.sim.scenario_params = OmegaConf.create({first.scenario: {"no_such_parameter": 1}})
    summary = collect(cfg)
    assert summary.written == 1 and len(summary.failed) == 1
    f = summary.failed[0]
    assert f["route_id"] == first.id and "no_such_parameter" in f["error"]
    left = sorted(p.name for p in tmp_path.iterdir())
    assert len(left) == 3 and {SUMMARY_FILE, HISTORY_FILE} <= set(left)  # and the one good clip: no leftovers
    assert not any(name.startswith(first.scenario + "_") for name in left)
    assert summary.per_scenario[first.scenario]["failed"] == 1


@pytest.mark.slow
def test_process_pool_and_cli(tmp_path: Path):
    r = subprocess.run([sys.executable, "-m", "deepsight.sim.collect", f"out={tmp_path}", "workers=2",
                        "max_routes=2", f"max_steps={STEPS}", f"hydra.run.dir={tmp_path / 'run'}"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    summary = json.loads((tmp_path / SUMMARY_FILE).read_text())
    assert summary["written"] == 2 and summary["failed"] == []
    assert "written 2, skipped 0" in r.stdout


def test_dagger_roll_outs_are_summed_by_trigger_and_only_written_ones_count(tmp_path: Path):
    from deepsight.sim.collect import RouteResult, format_summary, summarise

    def rolled(i: int, status: str, gate: dict | None) -> RouteResult:
        return RouteResult(i, "HardBreakRoute", f"clip{i}", status, frames=10, gate=gate)

    results = [
        rolled(0, "written", {"takeovers": {"collisions_vehicle": 2, "stall": 1}, "expert_steps": 30,
                              "learner_steps": 70, "ended_stuck": True}),
        rolled(1, "written", {"takeovers": {"collisions_layout": 1, "collisions_vehicle": 1}, "expert_steps": 10,
                              "learner_steps": 90, "ended_stuck": False}),
        rolled(2, "failed", {"takeovers": {"red_light": 5}, "expert_steps": 99, "learner_steps": 1,
                             "ended_stuck": True}),
    ]
    s = summarise(results, tmp_path, 1.0)
    assert s.dagger == {"clips": 2, "learner_steps": 160, "expert_steps": 40, "learner_share": 0.8,
                        "takeovers": {"collisions_layout": 1, "collisions_vehicle": 3, "stall": 1}, "ended_stuck": 1}
    text = format_summary(s)
    assert "DAgger roll-outs written: 2; the learner drove 80.0 % of their 200 steps; expert takeovers 5 " \
           "(collisions_layout 1, collisions_vehicle 3, stall 1); 1 ended stuck after a collision" in text
    # an expert-only collection has no DAgger line
    plain = summarise([rolled(3, "written", None)], tmp_path, 1.0)
    assert plain.dagger is None and "DAgger" not in format_summary(plain)
