"""A trained run drives closed loop: load_run rebuilds it from its checkpoint alone, live
inputs equal recorded ones, the agent is deterministic and the evaluator reports it."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from functools import partial
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from deepsight.config import from_dict
from deepsight.data.clips import find_clips
from deepsight.data.samples import SampleBuilder, SampleKey, index_samples
from deepsight.data.vision_cache import VisionFeatureCache
from deepsight.drive import DeepSightAgent, LiveFrames, LiveVision
from deepsight.evaluate import (
    agent_summary,
    evaluate_agent,
    predictions_path,
    resolved_agent_config,
    trace_path,
)
from deepsight.lit_module import DeepSightLitModule
from deepsight.model.deepsight import DeepSightModel
from deepsight.model.run import RunError, load_run
from deepsight.sim.agents import ExpertAgent, resample
from deepsight.sim.routes import RouteSpec
from deepsight.sim.sensors import SensorConfig, SensorSuite
from deepsight.sim.world import World
from tests.conftest import CONF, one_thread
from tests.test_train import run as train_run

ROUTE = RouteSpec(1083, "HardBreakRoute", 1083, 3)


@pytest.fixture(scope="module")
def trained(tmp_path_factory, sim_clips) -> Path:
    """A tiny `full` run (world queries and adaptive CoT) trained for a few steps."""
    tmp = tmp_path_factory.mktemp("drive") / "runs"
    with one_thread():
        train_run(tmp, sim_clips, "full")
    return tmp / "full"


def test_load_run_rebuilds_the_trained_model(trained, tmp_path):
    run = load_run(trained)
    assert not run.model.training and run.results["name"] == "full"
    assert run.inputs["cameras"][0] == "rgb_front" and run.inputs["jpeg_quality"] == 85
    assert run.inputs["pad_history"] is True and run.inputs["vision_tower"]
    lit = DeepSightLitModule.load_from_checkpoint(trained / "checkpoints" / "last.ckpt", weights_only=True)
    a, b = lit.model.state_dict(), run.model.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    same = load_run(trained / "checkpoints" / "last.ckpt")  # a .ckpt works too
    assert same.run_dir == trained and same.model.cfg == run.model.cfg

    with pytest.raises(RunError, match=r"no 'best' checkpoint|best.ckpt"):
        empty = tmp_path / "run"
        (empty / "checkpoints").mkdir(parents=True)
        load_run(empty, checkpoint="best")
    with pytest.raises(RunError, match="deepsight.train"):
        load_run(tmp_path / "nothing")
    # a checkpoint whose frozen tower was altered no longer matches its recorded fingerprint
    ck = torch.load(trained / "checkpoints" / "last.ckpt", weights_only=True)
    key = next(k for k in ck["state_dict"] if ".visual." in k)
    ck["state_dict"][key] = ck["state_dict"][key] + 1.0
    torch.save(ck, tmp_path / "tampered.ckpt")
    with pytest.raises(RunError, match="fingerprint"):
        load_run(tmp_path / "tampered.ckpt")
    del ck["hyper_parameters"]["inputs"]
    torch.save(ck, tmp_path / "old.ckpt")
    with pytest.raises(RunError, match=r"lacks \['inputs'\].*overwrite=true"):
        load_run(tmp_path / "old.ckpt")


def test_live_input_equals_the_recorded_one(sim_clips, tmp_path):
    """Drive a recorded route again (same seed, same world, the same expert): at every
    sample frame the live sample equals the clip's, images and numbers, bit for bit."""
    clip = find_clips(sim_clips).clips[0]
    meta = clip.meta
    route = RouteSpec(int(meta["route_id"]), meta["scenario"], int(meta["seed"]), int(meta["weather_id"]))
    cams = ["rgb_front", "rgb_front_left", "rgb_back"]
    live = LiveFrames(cams, "rgb_front", jpeg_quality=int(meta["jpeg_quality"]))
    sensors = yaml.safe_load((CONF / "sensors" / "default.yaml").read_text())
    world = World(sensors=SensorSuite(from_dict(SensorConfig, sensors, "sensors")))
    obs = world.reset(route, render=sorted(live.sensors))
    expert = ExpertAgent()
    expert.reset(route, world.geometry)
    recorded = SampleBuilder([clip], cams, pad_history=True, with_targets=False)
    now = SampleBuilder([live], cams, pad_history=True, with_targets=False)
    keys = {k.frame for k in index_samples([clip], stride=5, history=0)}
    compared = 0
    while not world.done and live.frames < clip.frames:
        t = live.add(obs)
        if t in keys:
            a, b = recorded(SampleKey(0, t)), now(SampleKey(0, t))
            assert sorted(a) == sorted(b)
            for k in a:
                if k not in ("clip",):
                    assert np.array_equal(np.asarray(a[k]), np.asarray(b[k])), (t, k)
            compared += 1
        obs = world.step(expert.act(obs))
    assert compared == len(keys) and compared >= 10


def test_live_vision_matches_the_training_cache(trained, sim_clips):
    run = load_run(trained)
    clip = find_clips(sim_clips).clips[0]
    cams, hist = run.inputs["cameras"], run.inputs["history_camera"]
    cache = VisionFeatureCache(run.model, cams, hist, trained / "vcache", pad_history=True)
    keys = [SampleKey(0, t) for t in (0, 5, 30)]
    with one_thread():
        cache.prepare([clip], keys, progress=False)
        live = LiveVision(run.model, run.processor, cams, hist)
        for k in keys:
            want = cache.get(clip, k.frame)
            assert torch.allclose(live.get(clip, k.frame), want, atol=1e-3)
    assert live.images_encoded == len(cams) * 3 + 4  # t=0 and 5 reuse history images


def test_resample_moves_a_plan_along_time():
    plan = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.5], [4.0, 1.0]])
    assert np.allclose(resample(plan, 0.5, 0.0, 4), plan)
    got = resample(plan, 0.5, 0.25, 4)
    assert np.allclose(got[0], [1.5, 0.0]) and np.allclose(got[-1], [4.5, 1.25])  # extrapolated


def test_agent_drives_deterministically_and_is_reported(trained, tmp_path):
    factory = partial(DeepSightAgent, run=str(trained))
    with one_thread():
        m1 = evaluate_agent(factory, [ROUTE], tmp_path / "a", workers=1, max_steps=30, progress=False)
        evaluate_agent(factory, [ROUTE], tmp_path / "b", workers=1, max_steps=30, progress=False)
    rec = [json.loads((tmp_path / d / "results" / "RouteScenario_1083_rep0.json").read_text())
           ["_checkpoint"]["records"][0] for d in "ab"]
    for r in rec:
        r["meta"].pop("duration_system")
    assert rec[0] == rec[1]
    preds = [[json.loads(x) for x in predictions_path(tmp_path / d, ROUTE).read_text().splitlines()] for d in "ab"]
    assert len(preds[0]) == 6  # 30 steps at 10 Hz, replans at 2 Hz
    for p in preds:
        for row in p:
            row.pop("latency_s"), row.pop("latency_parts_s")
    assert preds[0] == preds[1]
    assert len(trace_path(tmp_path / "a", ROUTE).read_text().splitlines()) == 30
    body = json.loads((tmp_path / "a" / "metrics.json").read_text())
    agent = body["agent"]
    assert agent["replans"] == 6 and agent["latency_s"]["n"] == 6 and agent["latency_s"]["p95"] > 0
    assert agent["decode_failures"] == sum(agent["decode_failure_reasons"].values())
    assert agent["cot_fired"] == sum(p["cot"] is not None for p in preds[0])
    assert m1.routes_expected == 1


def test_agent_cot_can_be_forced_closed_or_open(trained, tmp_path):
    """+agent.cot=never|always: no replan thinks / every replan does (the CoT text is kept)."""
    fired = {}
    with one_thread():
        for mode in ("never", "always"):
            evaluate_agent(partial(DeepSightAgent, run=str(trained), cot=mode), [ROUTE], tmp_path / mode, workers=1,
                           max_steps=10, progress=False)
            preds = [json.loads(x) for x in predictions_path(tmp_path / mode, ROUTE).read_text().splitlines()]
            fired[mode] = [p["cot"] is not None for p in preds]
    assert fired == {"never": [False, False], "always": [True, True]}
    with pytest.raises(ValueError, match="agent.cot='sometimes'"):
        DeepSightAgent(run=str(trained), cot="sometimes")


def test_agent_subcell_reaches_the_model_and_is_checked(trained, tmp_path, monkeypatch):
    """+agent.subcell=R is handed to every replan's predict (refine itself: test_action_tokens,
    test_model_generate); a negative or fractional radius is refused, naming the key."""
    seen = []
    original = DeepSightModel.predict

    def spy(self, *args, **kw):
        seen.append(kw.get("subcell"))
        return original(self, *args, **kw)

    monkeypatch.setattr(DeepSightModel, "predict", spy)
    with one_thread():
        evaluate_agent(partial(DeepSightAgent, run=str(trained), subcell=2), [ROUTE], tmp_path / "s",
                       workers=1, max_steps=10, progress=False)
    assert seen == [2, 2]
    for bad in (-1, 1.5):
        with pytest.raises(ValueError, match=f"agent.subcell={bad}"):
            DeepSightAgent(run=str(trained), subcell=bad)


def test_agent_path_route_drives_the_centre_line_at_the_plans_speed(trained, tmp_path, monkeypatch):
    """+agent.path=route (a diagnostic): every well-formed replan hands the follower the
    route's centre line ahead, spaced by the plan's own speed, not the plan's path; a
    malformed one keeps its fallback; a bad value is refused, naming the key."""
    from deepsight.geometry import plan_speed

    path = np.array([[1.0, 0.5], [2.0, 1.5], [3.0, 3.0], [4.0, 4.5]], np.float32)  # veers left
    original = DeepSightModel.predict

    def veering(self, *args, **kw):
        preds = original(self, *args, **kw)
        for p in preds:
            p.ok, p.reason, p.waypoints = True, None, path.copy()
        return preds

    monkeypatch.setattr(DeepSightModel, "predict", veering)
    with one_thread():
        evaluate_agent(partial(DeepSightAgent, run=str(trained), path="route"), [ROUTE], tmp_path / "r",
                       workers=1, max_steps=10, progress=False)
    preds = [json.loads(x) for x in predictions_path(tmp_path / "r", ROUTE).read_text().splitlines()]
    assert len(preds) == 2
    v = float(plan_speed(path, 0.5))
    for p in preds:
        wp = np.array(p["waypoints"])
        legs = np.linalg.norm(np.diff(np.vstack([[0.0, 0.0], wp]), axis=0), axis=1)
        assert legs[1:] == pytest.approx(np.full(3, v * 0.5), abs=0.05)  # the plan's speed ...
        assert np.abs(wp[:, 1]).max() < 0.5  # ... along the (straight) route, not the veering path
    assert json.loads(predictions_path(tmp_path / "r", ROUTE).with_name("agent.json").read_text())["path"] == "route"
    with pytest.raises(ValueError, match="agent.path='lane': must be one of"):
        DeepSightAgent(run=str(trained), path="lane")


def test_evaluate_cli_drives_a_run_and_writes_videos(trained, tmp_path):
    out = tmp_path / "eval"
    args = [sys.executable, "-m", "deepsight.evaluate", "agent=deepsight", f"agent.run={trained}", "routes=dev10",
            "max_steps=12", "workers=2", f"out={out}", "video=worst"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "CoT trigger rate" in done.stdout and "latency per replan" in done.stdout
    videos = sorted((out / "videos").glob("*.mp4"))
    assert len(videos) == 3
    import cv2

    cap = cv2.VideoCapture(str(videos[0]))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 12
    shutil.rmtree(out / "videos")


def test_dagger_collection_lets_the_run_drive_and_the_expert_label(trained, tmp_path):
    from deepsight.data.clips import read_anno
    from deepsight.sim.collect import collect

    summary = collect(["routes=dev10", "max_routes=1", "max_steps=15", "workers=1", f"out={tmp_path}",
                       f"driver={trained}"])
    assert summary.written == 1 and not summary.failed, summary
    clip = next(p for p in tmp_path.iterdir() if p.is_dir())
    meta = json.loads((clip / "meta.json").read_text())
    assert meta["driver"]["run"] == str(trained) and meta["driver"]["replans"] == 3
    gate = meta["driver"]["gate"]  # who drove each frame is on record
    assert gate["expert_steps"] + gate["learner_steps"] == 15 and gate["enabled"]
    # and the summary adds it up, takeovers by trigger (a 15-step drive: at most one)
    assert summary.dagger == {"clips": 1, "learner_steps": gate["learner_steps"], "expert_steps": gate["expert_steps"],
                              "learner_share": round(gate["learner_steps"] / 15, 4),
                              "takeovers": gate["takeovers"], "ended_stuck": int(gate["ended_stuck"])}
    assert len(read_anno(clip / "anno" / "00007.json.gz")["expert_plan"]) == 4
    assert meta["driver"]["agent"] == "deepsight.drive.DeepSightAgent" and meta["driver"]["args"] == {}
    # collecting again with other arguments for the agent never counts that clip as done,
    # and the arguments reach the agent (a bad value is refused before any route runs, naming it)
    other = collect(["routes=dev10", "max_routes=1", "max_steps=15", "workers=1", f"out={tmp_path}",
                     f"driver={trained}", "+driver_args.speed=plan"])
    assert other.written == 0 and len(other.failed) == 1 and "driver_args" in str(other.failed[0])
    with pytest.raises(ValueError, match=r"driver=.*driver_args=\{'speed': 'fast'\}\): agent.speed='fast'"):
        collect(["routes=dev10", "max_routes=1", "max_steps=15", "workers=1", f"out={tmp_path / 'new'}",
                 f"driver={trained}", "+driver_args.speed=fast"])
    assert not (tmp_path / "new").exists() or not any((tmp_path / "new").iterdir())
    with pytest.raises(ValueError, match="driver_args.sped: .*DeepSightAgent takes no argument 'sped'"):
        collect(["routes=dev10", "max_routes=1", "workers=1", f"out={tmp_path / 'typo'}", f"driver={trained}",
                 "+driver_args.sped=head"])  # refused before any route runs
    assert not (tmp_path / "typo").exists() or not any((tmp_path / "typo").iterdir())
    # or through another agent class
    again = collect(["routes=dev10", "max_routes=1", "max_steps=15", "workers=1", f"out={tmp_path}",
                     f"driver={trained}", "driver_agent=deepsight.drive.probe.TokenisedExpert"])
    assert again.written == 0 and len(again.failed) == 1
    assert "driver_agent" in str(again.failed[0]) and json.loads((clip / "meta.json").read_text()) == meta


def test_dart_noise_perturbs_the_executed_control_only():
    from deepsight.sim.noise import DartNoise, NoiseConfig
    from deepsight.sim.state import Control

    off = DartNoise(NoiseConfig(), route_seed=1)
    assert off.perturb(Control(0.3, 0.1, 0.0), "follow_lane", 10.0) == Control(0.3, 0.1, 0.0)
    cfg = NoiseConfig(enabled=True, rate_hz=10.0, warmup_s=1.0)
    a, b = DartNoise(cfg, route_seed=7), DartNoise(cfg, route_seed=7)
    base = Control(0.3, 0.0, 0.0)
    assert a.perturb(base, "follow_lane", 0.5) == base  # the pull-away stays clean
    assert a.perturb(base, "stop", 2.0) == base  # no new episode while the expert stops
    seq_a = [a.perturb(base, "follow_lane", 2.0 + 0.1 * i) for i in range(30)]
    seq_b = [b.perturb(base, "follow_lane", 2.0 + 0.1 * i) for i in range(30)]
    assert seq_a == seq_b and a.episodes >= 1 and any(abs(c.steer) > 0 for c in seq_a)  # seeded, real noise


def test_live_frames_name_what_is_missing():
    with pytest.raises(ValueError, match="unknown camera folder"):
        LiveFrames(["rgb_sideways"], "rgb_front")
    live = LiveFrames(["rgb_front"], "rgb_front")
    world = World()
    obs = world.reset(ROUTE)  # no sensors: the observation has no images
    with pytest.raises(KeyError, match="no CAM_FRONT image"):
        live.add(obs)
    with pytest.raises(ValueError, match="expected 0"):
        live.add(_at_frame(obs, 3))


def _at_frame(obs, frame):
    import dataclasses

    return dataclasses.replace(obs, frame=frame)


def test_manoeuvre_table_scores_the_runs_own_plans_against_its_labels(trained, sim_clips):
    """deepsight.drive.manoeuvres: per source, split and category, real plans of the run."""
    from deepsight.drive.manoeuvres import COLUMNS, categories, manoeuvre_table

    with one_thread():
        table = manoeuvre_table(trained, sim_clips, per_group=3, progress=False)
        by_light = manoeuvre_table(trained, sim_clips, per_group=1, progress=False, by_light=25.0)
    assert list(table.columns) == COLUMNS and not table.empty
    assert set(table.split) <= {"train", "val"}  # the run's own clips: split as its training split them
    assert set(table.source) == {"clean"} and set(table.light) == {"any"}
    assert set(table.category) <= {"brake", "hard_brake", "turn", "pull_away", "wait"}
    # split by the light: the same samples in all, each group of a light state
    assert set(by_light.light) <= {"red", "green", "none"} and "none" in set(by_light.light)
    assert table[table.category == "wait"][["label/cv", "plan/cv"]].isna().all().all()
    assert (table.samples <= 3).all() and table["reproduced_%"].between(0, 100).all()
    # the first generated waypoint, teacher-forced: a token's expected x, near constant velocity's scale
    ratios = table[table.category.isin(["brake", "hard_brake"])]
    assert ratios[["first tf/cv", "first label/cv"]].notna().all().all()
    assert ratios["first tf/cv"].between(-5, 20).all() and ratios["first label/cv"].between(0, 0.8 + 1e-9).all() \
        if not ratios.empty else True
    assert table[table.category.isin(["turn", "pull_away"])]["first tf/cv"].isna().all()
    # the labels of every counted sample are in their category (the plans are scored by the same rule)
    clips = find_clips(sim_clips).clips
    b = SampleBuilder(clips, cameras=(), load_images=False, labels="expert_plan", pad_history=True)
    keys = index_samples(clips, 5, history=0)
    speed = np.array([b.motion(k)[0] for k in keys])
    wp = np.stack([b.motion(k)[1] for k in keys])
    counts = {c: int(m.sum()) for c, m in categories(speed, wp).items()}
    assert counts["wait"] == counts["rest"] - counts["pull_away"]
    for cat, n in table.groupby("category").samples.sum().items():
        assert n <= counts[cat]


def test_vision_probe_fits_and_scores_held_out_clips(trained, sim_clips, tmp_path):
    """deepsight.drive.vision_probe: labels from the annotations, the run's own tokens, a
    held-out clip; with two clips one is held out (k % 5 == 0) and the other fitted."""
    from deepsight.data.scene_facts import agent_ahead, red_light
    from deepsight.drive.vision_probe import probe
    from deepsight.metrics.validation import balanced_accuracy

    assert balanced_accuracy(np.array([1.0, -1.0, 2.0]), np.array([True, False, False])) == 0.75
    assert np.isnan(balanced_accuracy(np.array([1.0]), np.array([True])))
    clip = find_clips(sim_clips).clips[0]
    assert isinstance(agent_ahead(clip, 0, 15.0), bool)

    class Lit:  # one frame's annotation: the ego's light 4 m ahead, another light not for the ego
        def __init__(self, state):
            self.boxes = [{"class": "ego_vehicle"},
                          {"class": "traffic_light", "affects_ego": False, "distance": 2.0, "state": "green"},
                          {"class": "traffic_light", "affects_ego": True, "distance": 4.0, "state": state}]

        def anno(self, frame):
            return {"bounding_boxes": self.boxes}

    assert red_light(Lit("red"), 0, 6.0) is True and red_light(Lit("green"), 0, 6.0) is False
    assert red_light(Lit("red"), 0, 3.0) is None and red_light(Lit("yellow"), 0, 6.0) is None
    # a malformed annotation is named, not skipped
    import gzip
    import json
    import shutil

    from deepsight.data.clips import ClipError

    broken = tmp_path / "broken"
    shutil.copytree(sim_clips, broken)
    first = sorted(p for p in broken.iterdir() if p.is_dir())[0]
    f = first / "anno" / "00000.json.gz"
    a = json.loads(gzip.open(f).read())
    a.pop("bounding_boxes")
    with gzip.open(f, "wt") as out:
        json.dump(a, out)
    with one_thread(), pytest.raises(ClipError, match="00000.json.gz: cannot read the 'light' label"):
        probe(trained, broken, cache_dir=tmp_path / "vision", progress=False, target="light")
    with one_thread():
        r = probe(trained, sim_clips, cache_dir=tmp_path / "vision", progress=False)
    assert r["clips"] == 2 and r["train_samples"] > 0 and r["test_samples"] > 0
    assert 0.0 <= r["positive_share"] <= 1.0
    for k in ("train_balanced_accuracy", "test_balanced_accuracy"):  # nan when a split holds one class only
        assert np.isnan(r[k]) or 0.0 <= r[k] <= 1.0


@pytest.fixture(scope="module")
def headed(tmp_path_factory, sim_clips) -> tuple[Path, dict]:
    """A tiny run with the speed, hazard and scene heads (its runs folder, its record)."""
    runs = tmp_path_factory.mktemp("speed_head") / "runs"
    with one_thread():
        rec = train_run(runs, sim_clips, "no_wm_no_cot", "model.speed_head=true", "model.hazard_head=true",
                        "model.scene_head=true")
    return runs, rec


def test_agent_drives_by_the_speed_head(trained, headed, monkeypatch):
    """agent.speed=auto (the default) on a run with the head, or =head: every replan's plan
    is the generated path re-timed to the head's speed (logged as head_speed), and the run's
    own validation scores the head; auto on a run without the head drives its plan, and the
    evaluation's identity records what auto resolved to; =head on a run without the head is
    refused, naming the key."""
    from deepsight.drive.agent import retime

    runs, rec = headed
    path = np.array([[1.0, 0.0], [2.0, 0.5], [3.0, 1.0], [4.0, 1.5]], np.float32)
    original = DeepSightModel.predict

    def well_formed(self, *args, **kw):  # a 4-step model's own tokens may not parse: give it a path
        preds = original(self, *args, **kw)
        for p in preds:
            p.ok, p.reason, p.waypoints = True, None, path.copy()
        return preds

    with one_thread():
        assert rec["metrics"]["val/loss_speed"] > 0 and rec["metrics"]["val/speed_mae_head"] >= 0
        assert rec["metrics"]["val/loss_hazard"] > 0  # the training samples carry the hazard flags
        assert {"val/hazard_bacc_agent_ahead", "val/hazard_bacc_red_light"} <= set(rec["metrics"])
        assert rec["metrics"]["val/loss_scene"] > 0 and "val/scene_bacc_should_brake" in rec["metrics"]
        monkeypatch.setattr(DeepSightModel, "predict", well_formed)
        out = runs.parent / "eval"
        # speed left at auto: a run with the head drives by it
        evaluate_agent(partial(DeepSightAgent, run=str(runs / "no_wm_no_cot")), [ROUTE], out,
                       workers=1, max_steps=10, progress=False)
    preds = [json.loads(x) for x in predictions_path(out, ROUTE).read_text().splitlines()]
    assert len(preds) == 2
    for p in preds:
        assert p["head_speed"] > 0
        assert np.array(p["waypoints"]) == pytest.approx(retime(path, p["head_speed"], 0.5), abs=2e-3)
        assert len(p["hazards"]) == 2 and all(0.0 <= x <= 1.0 for x in p["hazards"])
    assert json.loads(predictions_path(out, ROUTE).with_name("agent.json").read_text())["speed"] == "head"

    # agent.hazard_brake: a replan whose hazard probability reaches it holds at rest
    flags = iter([[0.9, 0.1], [0.2, 0.3]])

    def hazard_then_clear(self, *args, **kw):
        preds = well_formed(self, *args, **kw)
        for p in preds:
            p.hazards = next(flags)
        return preds

    monkeypatch.setattr(DeepSightModel, "predict", hazard_then_clear)
    braked = runs.parent / "eval_brake"
    with one_thread():
        evaluate_agent(partial(DeepSightAgent, run=str(runs / "no_wm_no_cot"), hazard_brake=0.5), [ROUTE], braked,
                       workers=1, max_steps=10, progress=False)
    held, clear = [json.loads(x) for x in predictions_path(braked, ROUTE).read_text().splitlines()]
    assert held["hazards"] == [0.9, 0.1] and np.array(held["waypoints"]) == pytest.approx(retime(path, 0.0, 0.5),
                                                                                          abs=2e-3)
    assert np.array(clear["waypoints"]) == pytest.approx(retime(path, clear["head_speed"], 0.5), abs=2e-3)
    agent_json = json.loads(predictions_path(braked, ROUTE).with_name("agent.json").read_text())
    assert (agent_json["hazard_brake"], agent_json["hazard_held"]) == (0.5, 1)
    assert agent_summary([ROUTE], braked)["hazard_held"] == 1
    with pytest.raises(ValueError, match="model.hazard_head"):
        DeepSightAgent(run=str(trained), hazard_brake=0.5)
    for bad in (1.5, "high"):
        with pytest.raises(ValueError, match=f"agent.hazard_brake={bad!r}: must be a probability"):
            DeepSightAgent(run=str(runs / "no_wm_no_cot"), hazard_brake=bad)

    # agent.creep: after the standstill, a plan that keeps the car at rest is driven at the
    # creep speed for creep_s, unless a hazard flag is raised
    at_rest = np.zeros((4, 2), np.float32)
    raised = {"flags": [0.1, 0.2]}

    def resting(self, *args, **kw):
        preds = original(self, *args, **kw)
        for p in preds:
            p.ok, p.reason, p.waypoints, p.hazards = True, None, at_rest.copy(), list(raised["flags"])
        return preds

    monkeypatch.setattr(DeepSightModel, "predict", resting)
    crept = runs.parent / "eval_creep"
    creeper = partial(DeepSightAgent, run=str(runs / "no_wm_no_cot"), speed="plan", creep=0.5, creep_s=1.0)
    with one_thread():
        evaluate_agent(creeper, [ROUTE], crept, workers=1, max_steps=20, progress=False)
    creep_preds = [json.loads(x) for x in predictions_path(crept, ROUTE).read_text().splitlines()]
    # frame 0: 0.1 s at rest; frame 5: 0.6 s >= 0.5, a creep of 10 steps (frames 5 and 10);
    # frame 15: the clock restarted when the window ended
    assert [p["creep"] for p in creep_preds] == [False, True, True, False]
    for p in creep_preds:
        want = retime(at_rest, 1.5 if p["creep"] else 0.0, 0.5)
        assert np.array(p["waypoints"]) == pytest.approx(want, abs=2e-3)
    agent_json = json.loads(predictions_path(crept, ROUTE).with_name("agent.json").read_text())
    assert (agent_json["creep"], agent_json["creeps"], agent_json["crept"]) == (0.5, 1, 2)
    assert (agent_summary([ROUTE], crept)["creeps"], agent_summary([ROUTE], crept)["crept"]) == (1, 2)
    raised["flags"] = [0.1, 0.7]  # a red light flagged: the car stays
    with one_thread():
        evaluate_agent(creeper, [ROUTE], runs.parent / "eval_creep_flagged", workers=1, max_steps=20,
                       progress=False)
    flagged = predictions_path(runs.parent / "eval_creep_flagged", ROUTE)
    assert [json.loads(x)["creep"] for x in flagged.read_text().splitlines()] == [False] * 4
    for bad in (0, -1.0, True, "soon"):
        with pytest.raises(ValueError, match=f"agent.creep={bad!r}: must be a positive number of seconds"):
            DeepSightAgent(run=str(runs / "no_wm_no_cot"), creep=bad)
    with pytest.raises(ValueError, match="agent.creep_speed=None: must be a positive number of m/s"):
        DeepSightAgent(run=str(runs / "no_wm_no_cot"), creep=20, creep_speed=None)

    # agent.speed_quantile: the head's speed is read as that quantile of its distribution
    from deepsight.drive.agent import head_quantile

    monkeypatch.setattr(DeepSightModel, "predict", well_formed)
    cautious = runs.parent / "eval_quantile"
    with one_thread():
        evaluate_agent(partial(DeepSightAgent, run=str(runs / "no_wm_no_cot"), speed_quantile=0.3), [ROUTE],
                       cautious, workers=1, max_steps=10, progress=False)
    for p, mean in zip([json.loads(x) for x in predictions_path(cautious, ROUTE).read_text().splitlines()],
                       [p["head_speed"] for p in preds], strict=True):
        assert p["head_speed"] == pytest.approx(mean, abs=1e-3)  # the same head, logged as before ...
        assert 0.0 <= p["head_quantile_speed"] != p["head_speed"]  # ... read at its 30 % quantile
        assert np.array(p["waypoints"]) == pytest.approx(retime(path, p["head_quantile_speed"], 0.5), abs=2e-3)
    assert json.loads(predictions_path(cautious, ROUTE).with_name("agent.json").read_text())["speed_quantile"] == 0.3
    with pytest.raises(ValueError, match="agent.speed_quantile reads the target-speed head"):
        DeepSightAgent(run=str(trained), speed_quantile=0.3)  # a run without the head
    with pytest.raises(ValueError, match="agent.speed_quantile reads the target-speed head"):
        DeepSightAgent(run=str(runs / "no_wm_no_cot"), speed="plan", speed_quantile=0.3)
    with pytest.raises(ValueError, match=r"agent.speed_quantile=1.0: must be a probability in \(0, 1\)"):
        DeepSightAgent(run=str(runs / "no_wm_no_cot"), speed_quantile=1.0)
    assert head_quantile([0.0, 1.0], 0.5) == pytest.approx(1.0)

    plain = {"_target_": "deepsight.drive.DeepSightAgent", "run": str(runs / "no_wm_no_cot")}
    assert resolved_agent_config(plain)["speed"] == "head"
    assert resolved_agent_config({**plain, "speed": "auto"})["speed"] == "head"
    assert resolved_agent_config({**plain, "speed": "plan"})["speed"] == "plan"
    assert "speed" not in resolved_agent_config({**plain, "run": str(trained)})  # as identities before auto
    assert DeepSightAgent(run=str(trained)).speed_mode == "plan"
    with pytest.raises(ValueError, match="model.speed_head"):
        DeepSightAgent(run=str(trained), speed="head")
    with pytest.raises(ValueError, match="agent.speed='fast'"):
        DeepSightAgent(run=str(trained), speed="fast")


def test_confusion_table_reads_each_sample_as_recorded_and_changed(headed, sim_clips, tmp_path):
    """deepsight.drive.confusion: per flag, the heads and the plan on the recorded input, at
    other ego speeds and with a static history; a run trained with model.ego_motion=false
    gives the same answers at every speed (it never sees the number), one with it does not.
    --approach: the plan's offset at 2 s as recorded, at speed 2 and with the far point moved
    straight ahead, which a run trained with model.ego_far_route=false never sees."""
    from deepsight.conventions import LANEFOLLOW
    from deepsight.drive.confusion import (
        APPROACH_COLUMNS,
        COLUMNS,
        approach_inputs,
        approach_table,
        confusion_table,
    )

    runs, _ = headed
    with one_thread():
        train_run(tmp_path, sim_clips, "no_wm_no_cot", "model.speed_head=true", "model.hazard_head=true",
                  "model.ego_motion=false", "model.ego_far_route=false")
        shown = confusion_table(runs / "no_wm_no_cot", sim_clips, samples=2, progress=False)
        blind = confusion_table(tmp_path / "no_wm_no_cot", sim_clips, samples=2, progress=False)
        # min_speed 0 and turn_m -1: every straight-on sample counts as "turn ahead" (the two
        # sim clips hold no junction), so the control group is empty and said so
        near = {name: approach_table(r / "no_wm_no_cot", sim_clips, samples=2, min_speed=0.0, turn_m=-1.0,
                                     progress=False) for name, r in (("shown", runs), ("blind", tmp_path))}
    config = json.loads((tmp_path / "no_wm_no_cot" / "results.json").read_text())["config"]["model"]
    assert config["ego_motion"] is False and config["ego_far_route"] is False
    for table in near.values():
        assert list(table.columns) == APPROACH_COLUMNS
        turn = table[table.group == "turn_ahead"].set_index("input")
        assert list(turn.index) == ["recorded", "speed=2", "far straight"] and (turn.samples == 2).all()
        assert (turn.lateral_2s_m.dropna() >= 0).all() and turn["early_turn_%"].dropna().between(0, 100).all()
        control = table[table.group == "straight_ahead"]
        assert len(control) == 1 and control.samples.iloc[0] == 0
    turn = near["blind"][near["blind"].group == "turn_ahead"].set_index("input")
    for col in ("early_turn_%", "lateral_2s_m", "fallbacks"):  # blind to the far point and the speed number
        assert turn[col]["far straight"] == turn[col]["recorded"] == turn[col]["speed=2"] or turn[col].isna().all()
    sample = {"speed": 7.0, "acceleration": np.ones(2, np.float32), "far_point": np.array([30.0, 40.0], np.float32),
              "command_far": 1}
    changed = approach_inputs(sample, [2.0])
    assert list(changed) == ["recorded", "speed=2", "far straight"] and changed["recorded"] is sample
    assert changed["far straight"]["far_point"].tolist() == [50.0, 0.0]
    assert changed["far straight"]["command_far"] == LANEFOLLOW and changed["speed=2"]["speed"] == 2.0
    for table in (shown, blind):
        assert list(table.columns) == COLUMNS and set(table.flag) == {"agent_ahead", "clear"}
        clear = table[table.flag == "clear"].set_index("input")
        assert list(clear.index) == ["recorded", "speed=0", "speed=8", "static history"]
        assert (clear.samples == 2).all() and clear["hazard_%"].between(0, 100).all() and (clear.head_v >= 0).all()
    clear = {name: t[t.flag == "clear"].set_index("input") for name, t in (("shown", shown), ("blind", blind))}
    assert clear["shown"].head_v["speed=0"] != clear["shown"].head_v["speed=8"]
    blind = clear["blind"]
    for col in ("hazard_%", "head_v", "fallbacks"):
        assert blind[col]["speed=0"] == blind[col]["speed=8"] == blind[col]["recorded"]
    if blind.fallbacks["recorded"] < 2:  # plans that decoded: the same plan at every speed
        assert blind.plan_v["speed=0"] == blind.plan_v["speed=8"] == blind.plan_v["recorded"]
    ahead = shown[shown.flag == "agent_ahead"]  # the two sim clips may hold no such sample: said with n = 0
    assert (ahead.samples > 0).all() or (len(ahead) == 1 and ahead.samples.iloc[0] == 0)


def test_an_unreadable_checkpoint_is_named_when_speed_auto_resolves(tmp_path):
    """speed=auto reads the run's recorded model config for the evaluation's identity: a
    damaged checkpoint is a RunError naming it, before any route drives."""
    ckpt = tmp_path / "checkpoints" / "last.ckpt"
    ckpt.parent.mkdir()
    ckpt.write_bytes(b"not a checkpoint")
    with pytest.raises(RunError, match=rf"{ckpt}: not a readable checkpoint"):
        resolved_agent_config({"_target_": "deepsight.drive.DeepSightAgent", "run": str(tmp_path)})
