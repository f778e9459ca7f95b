"""Replaying evaluated routes into videos: exact re-simulation, the MP4, the route lookup, errors."""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np
import pytest

from deepsight.evaluate import evaluate_agent
from deepsight.geometry import to_ego
from deepsight.sim.agents import ExpertAgent
from deepsight.sim.bev import BevConfig, world_to_bev
from deepsight.sim.records import metric_info_path
from deepsight.sim.replay import (
    ReplayError,
    ego_to_bev_px,
    find_routes,
    main,
    move_frame,
    render_videos,
    replay_route,
    worst_routes,
)
from deepsight.sim.routes import RouteSpec
from deepsight.sim.state import Actor

ROUTE = RouteSpec(1, "HardBreakRoute", 1, 0)
STEPS = 60


def _metric_dir(d: Path, route: RouteSpec = ROUTE) -> Path:
    return metric_info_path(d, route).parent


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("videos"))
    return dst


@pytest.fixture(scope="module")
def eval_dir(tmp_path_factory) -> Path:
    """One short expert route, plus a model agent's predictions log with three replans."""
    out = tmp_path_factory.mktemp("replay") / "eval"
    evaluate_agent(ExpertAgent, [ROUTE], out, workers=1, max_steps=STEPS, progress=False)
    preds = [
        {"frame": 0, "t": 0.0, "waypoints": [[2, 0], [4, 0.2], [6, 0.5], [8, 1.0]], "cot": None, "ok": True},
        {"frame": 20, "t": 2.0, "waypoints": [[3, 0], [6, -0.3], [9, -0.8], [12, -1.5]],
         "cot": "The lead vehicle brakes hard; I slow down and keep my lane. " * 5, "ok": True},
        {"frame": 40, "t": 4.0, "waypoints": [[1, 0], [2, 0], [3, 0], [4, 0]], "cot": None, "ok": False},
    ]
    (_metric_dir(out) / "predictions.jsonl").write_text("".join(json.dumps(p) + "\n" for p in preds))
    return out


def test_replay_writes_an_exact_video(eval_dir: Path) -> None:
    trace = (_metric_dir(eval_dir) / "trace.jsonl").read_text().splitlines()
    assert len(trace) == STEPS
    results = render_videos(eval_dir, "all", progress=False)
    assert len(results) == 1
    r = results[0]
    assert r.route_id == "RouteScenario_1_rep0" and r.diverged_at is None and r.max_error_m <= 1e-6
    assert r.path == eval_dir / "videos" / "RouteScenario_1_rep0.mp4" and r.path.is_file()
    assert r.frames == len(trace)
    cap = cv2.VideoCapture(str(r.path))
    assert cap.isOpened()
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == len(trace)
    # BEV 128 px x 3 beside the 140 x 84 camera scaled to the same height, over the text panel
    width = 384 + round(140 * 384 / 84 / 2) * 2
    size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    assert size[0] == width and size[1] > 384 and size[1] % 2 == 0
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    assert len(frames) == len(trace)
    f = frames[25]
    assert f.shape[:2] == (size[1], size[0])
    assert f.reshape(-1, 3).std(axis=0).max() > 20  # not one colour
    assert not np.array_equal(frames[0][:384], frames[-1][:384])  # the scene moves


def test_a_changed_trace_is_reported_as_divergence(eval_dir: Path, tmp_path: Path) -> None:
    d = _copy(eval_dir, tmp_path / "eval")
    f = _metric_dir(d) / "trace.jsonl"
    rows = [json.loads(line) for line in f.read_text().splitlines()]
    rows[30]["x"] += 0.01
    f.write_text("".join(json.dumps(r) + "\n" for r in rows))
    r = replay_route(d, ROUTE, scale=1)
    assert r.diverged_at == 30 and r.frames == STEPS and r.max_error_m == pytest.approx(0.01)


def test_missing_trace_names_the_file(eval_dir: Path, tmp_path: Path, capsys) -> None:
    d = _copy(eval_dir, tmp_path / "eval")
    trace = _metric_dir(d) / "trace.jsonl"
    trace.unlink()
    with pytest.raises(ReplayError, match=r"trace\.jsonl: no trace \(evaluate with this version\)") as e:
        replay_route(d, ROUTE)
    assert str(trace) in str(e.value)
    assert main([str(d), "1"]) == 1  # the CLI reports the route and goes on
    assert "no trace" in capsys.readouterr().err
    assert main([str(d), "999"]) == 2
    assert "no route ['999']" in capsys.readouterr().err


def test_find_and_worst_routes(eval_dir: Path, tmp_path: Path) -> None:
    [(route, rec)] = find_routes(eval_dir)
    assert route == ROUTE and rec["route_id"] == "RouteScenario_1_rep0"
    # a second route with the same score and one with a lower score: ties go by route id
    d = _copy(eval_dir, tmp_path / "eval")
    for rid, score in ((7, rec["scores"]["score_composed"]), (3, rec["scores"]["score_composed"]), (5, 0.0)):
        other = RouteSpec(rid, ROUTE.scenario, rid, 0)
        r = json.loads(json.dumps(rec))
        r.update(route_id=f"RouteScenario_{rid}_rep0",
                 save_name=metric_info_path(d, other).parent.name)
        r["scores"]["score_composed"] = score
        (d / "results" / f"RouteScenario_{rid}_rep0.json").write_text(json.dumps({"_checkpoint": {"records": [r]}}))
        _metric_dir(d, other).mkdir(parents=True)
        (_metric_dir(d, other) / "route.json").write_text(json.dumps(asdict(other)))
    assert [r.id for r, _ in find_routes(d)] == [1, 3, 5, 7]
    assert [r.id for r, _ in worst_routes(d, k=3)] == [5, 1, 3]
    assert render_videos(d, "none") == []


def test_frame_helpers_agree_with_the_bev() -> None:
    cfg = BevConfig()
    ego = Actor(1, "ego", x=12.0, y=-3.0, yaw=0.7, length=4.9, width=2.1, height=1.5)
    pts = np.array([[15.0, -1.0], [10.0, -8.0], [12.0, -3.0]])
    assert np.allclose(ego_to_bev_px(to_ego(pts, ego.x, ego.y, ego.yaw), cfg), world_to_bev(pts, ego, cfg))
    assert np.allclose(ego_to_bev_px(np.zeros((1, 2)), cfg), [[64, 64]])
    # a replan's waypoints carried into a later frame land where they are in the world
    src, dst = (0.0, 0.0, 0.0), (5.0, 1.0, 0.3)
    wp = np.array([[5.0, 1.0], [10.0, 2.0]])
    moved = move_frame(wp, src, dst)
    assert np.allclose(moved[0], [0.0, 0.0]) and np.allclose(to_ego(wp, *dst), moved)
