"""The closed-loop runner: files in Bench2Drive's format, scoring, resuming, the CLI."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from deepsight.evaluate import (
    EvaluationError,
    agent_factory_from_config,
    check_identity,
    driver_identity,
    evaluate_agent,
    identity_hash,
)
from deepsight.metrics.bench2drive import load_results
from deepsight.sim.agents import ConstantSpeedAgent, ExpertAgent
from deepsight.sim.routes import RouteSpec, load_routes
from tests.conftest import ROOT, shared_path

ROUTES = [RouteSpec(1, "HardBreakRoute", 1, 0), RouteSpec(2, "DynamicObjectCrossing", 1, 1),
          RouteSpec(3, "VanillaNonSignalizedTurnEncounterStopsign", 2, 2), RouteSpec(4, "YieldToEmergencyVehicle", 1, 3)]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("eval")
    m_exp = evaluate_agent(ExpertAgent, ROUTES, out / "expert", workers=2, progress=False)
    m_const = evaluate_agent(ConstantSpeedAgent, ROUTES, out / "const", workers=1, progress=False)
    return {"out": out, "expert": m_exp, "const": m_const}


def test_writes_bench2drive_files(runs: dict) -> None:
    d = runs["out"] / "expert"
    for r in ROUTES:
        rec_file = d / "results" / f"RouteScenario_{r.id}_rep0.json"
        records = json.loads(rec_file.read_text())["_checkpoint"]["records"]
        assert len(records) == 1 and records[0]["route_id"] == f"RouteScenario_{r.id}_rep0"
        info = d / "metric" / records[0]["save_name"] / "metric_info.json"
        assert info.is_file() and "0" in json.loads(info.read_text())
    merged = json.loads((d / "merged.json").read_text())
    assert merged["eval num"] == 4 and len(merged["_checkpoint"]["records"]) == 4
    metrics = json.loads((d / "metrics.json").read_text())
    assert metrics["routes_expected"] == 4 and metrics["comfort_routes"] == 4
    assert len(load_results(d / "results").records) == 4


def test_expert_scores_far_above_constant_speed(runs: dict) -> None:
    e, c = runs["expert"], runs["const"]
    assert e.driving_score == pytest.approx(100.0) and e.success_rate == pytest.approx(100.0)
    assert c.driving_score < 60.0 and c.success_rate <= 25.0
    assert c.infraction_counts["collisions_pedestrian"] >= 1
    assert c.infraction_counts["stop_infraction"] == 1
    assert c.infraction_counts["yield_emergency_vehicle_infractions"] == 1
    assert sum(e.infraction_counts[k] for k in e.infraction_counts if k != "min_speed_infractions") == 0
    # the stop-sign route carries its junction fraction: Traffic Signs is computable
    assert e.abilities["Traffic_Signs"] == pytest.approx(100.0)
    assert "Traffic_Signs" not in e.not_computable


def test_resume_skips_finished_routes(runs: dict, capsys) -> None:
    d = runs["out"] / "expert"
    stamp = {p: p.stat().st_mtime_ns for p in (d / "results").glob("*.json")}
    m = evaluate_agent(ExpertAgent, ROUTES, d, workers=2, progress=False)
    assert "4 of 4 routes already have results" in capsys.readouterr().out
    assert {p: p.stat().st_mtime_ns for p in (d / "results").glob("*.json")} == stamp
    assert m.driving_score == runs["expert"].driving_score


def test_a_route_driven_by_another_agent_is_not_resumed(tmp_path: Path) -> None:
    """Each finished route records what drove it (driven_by.json); resuming it under another
    identity is refused, naming the file, even where the folder's evaluate.json is gone."""
    d = tmp_path / "cs"
    evaluate_agent(ConstantSpeedAgent, ROUTES[:2], d, workers=1, progress=False, max_steps=15, identity="aaaaaaaaaaaa")
    files = sorted(d.glob("metric/*/driven_by.json"))
    assert len(files) == 2 and json.loads(files[0].read_text()) == {"identity": "aaaaaaaaaaaa"}
    m = evaluate_agent(ConstantSpeedAgent, ROUTES[:2], d, workers=1, progress=False, max_steps=15,
                       identity="aaaaaaaaaaaa")  # the same driver resumes: nothing to drive
    assert m.routes_evaluated == 2
    with pytest.raises(EvaluationError, match=r"2 finished route\(s\) .* driven by something else") as e:
        evaluate_agent(ExpertAgent, ROUTES[:2], d, workers=1, progress=False, max_steps=15, identity="bbbbbbbbbbbb")
    assert "driven_by.json" in str(e.value)
    files[0].write_text("{not json")  # a damaged record is named, not skipped or taken as a match
    with pytest.raises(EvaluationError, match="driven_by.json: unreadable"):
        evaluate_agent(ConstantSpeedAgent, ROUTES[:2], d, workers=1, progress=False, max_steps=15,
                       identity="aaaaaaaaaaaa")


def test_a_longer_route_list_resumes_the_routes_done(tmp_path: Path) -> None:
    """Two routes, then three in the same folder (32 eval routes, then all 80): the driver is
    the same, so only the new route drives; records whose hash still held the former route
    list count as this driver's, while another sim setting is refused."""
    ident = {"agent": {"speed": 9.0}, "agent_name": "constant_speed", "routes": ["1", "2"], "sim": {"hz": 10.0},
             "max_steps": 15, "checkpoint": None}
    d = tmp_path / "cs"
    assert check_identity(d, ident) == {identity_hash(driver_identity(ident))}
    evaluate_agent(ConstantSpeedAgent, ROUTES[:2], d, workers=1, progress=False, max_steps=15,
                   identity=identity_hash(ident))  # the former hash: route list included
    stamp = {p: p.stat().st_mtime_ns for p in (d / "results").glob("*.json")}
    longer = {**ident, "routes": ["1", "2", "3"]}
    accepted = check_identity(d, longer)
    assert accepted == {identity_hash(ident), identity_hash(driver_identity(longer))}
    assert json.loads((d / "evaluate.json").read_text())["routes"] == ["1", "2", "3"]
    m = evaluate_agent(ConstantSpeedAgent, ROUTES[:3], d, workers=1, progress=False, max_steps=15,
                       identity=identity_hash(driver_identity(longer)), accepted=accepted)
    assert m.routes_evaluated == 3 and {p: p.stat().st_mtime_ns for p in stamp} == stamp
    # the former records now carry the driver's hash: a third list resumes without the old one
    driven = {json.loads(f.read_text())["identity"] for f in d.glob("**/driven_by.json")}
    assert driven == {identity_hash(driver_identity(longer))}
    check_identity(d, {**ident, "routes": ["1"]})
    shorter = check_identity(d, longer)
    assert identity_hash(ident) not in shorter
    assert evaluate_agent(ConstantSpeedAgent, ROUTES[:3], d, workers=1, progress=False, max_steps=15,
                          identity=identity_hash(driver_identity(longer)), accepted=shorter).routes_evaluated == 3
    with pytest.raises(EvaluationError, match=r"different \['sim'\]"):
        check_identity(d, {**longer, "sim": {"hz": 20.0}})
    (d / "evaluate.json").write_text("{not json")  # a damaged record is named, the routes kept
    with pytest.raises(EvaluationError, match="evaluate.json: unreadable"):
        check_identity(d, longer)
    assert len(list((d / "results").glob("*.json"))) == 3


def test_a_failing_agent_is_reported_not_dropped(tmp_path: Path, capsys) -> None:
    class BrokenOnRoute1(ConstantSpeedAgent):
        def reset(self, route, geometry):
            super().reset(route, geometry)
            self.broken = route.id == 1

        def act(self, obs):
            if self.broken:
                raise RuntimeError("model exploded")
            return super().act(obs)

    m = evaluate_agent(BrokenOnRoute1, ROUTES[:2], tmp_path, workers=1, progress=False, max_steps=20)
    assert "RouteScenario_1_rep0 (HardBreakRoute): RuntimeError: model exploded" in capsys.readouterr().err
    failures = json.loads((tmp_path / "failures.json").read_text())
    assert [f["route_id"] for f in failures] == ["RouteScenario_1_rep0"]
    assert m.routes_evaluated == 1 and m.missing_routes == 1  # counted as missing, not dropped
    with pytest.raises(EvaluationError, match="no route produced a result"):
        evaluate_agent(BrokenOnRoute1, ROUTES[:1], tmp_path / "all_broken", workers=1, progress=False)


def test_records_hold_to_the_contract(runs: dict) -> None:
    tool = shared_path("tools", "b2d_contract.py")
    for name in ("expert", "const"):
        merged = runs["out"] / name / "merged.json"
        res = subprocess.run([sys.executable, str(tool), "results", str(merged), "--routes", "4"],
                             capture_output=True, text=True)
        assert res.returncode == 0, res.stdout + res.stderr


def test_configs_compose() -> None:
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
            cfg = compose(config_name="evaluate", overrides=["agent=constant_speed", "routes=eval", "workers=1"])
    finally:
        GlobalHydra.instance().clear()
    assert cfg.workers == 1 and cfg.sim.hz == 10.0 and cfg.paths.runs
    assert len(load_routes(cfg.routes)) == 80
    agent = agent_factory_from_config(cfg.agent)()
    assert isinstance(agent, ConstantSpeedAgent) and agent.speed == 9.0


def test_cli_runs_and_scores(tmp_path: Path) -> None:
    out = tmp_path / "cli"
    env = {**os.environ, "DEEPSIGHT_ROOT": str(tmp_path)}
    res = subprocess.run([sys.executable, "-m", "deepsight.evaluate", "agent=constant_speed", "routes=dev10",
                          "max_steps=30", f"out={out}", "workers=2"], capture_output=True, text=True, cwd=ROOT,
                         env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "routes: 10 evaluated of 10 expected" in res.stdout and "Multi-Ability" in res.stdout
    assert len(list((out / "results").glob("*.json"))) == 10 and (out / "metrics.json").is_file()
    # Hydra's config and log go into out=, not into a dated folder beside it
    assert (out / ".hydra" / "config.yaml").is_file() and not (tmp_path / "runs" / "evaluate").exists()
    # resuming the folder with another agent is refused, naming what differs; nothing is overwritten
    again = subprocess.run([sys.executable, "-m", "deepsight.evaluate", "agent=expert", "routes=dev10",
                            "max_steps=30", f"out={out}", "workers=2", "video=none"], capture_output=True,
                           text=True, cwd=ROOT, env=env, timeout=300)
    assert again.returncode != 0 and "evaluate.json" in again.stderr and "'agent'" in again.stderr
    assert len(list((out / "results").glob("*.json"))) == 10
