"""How routes ended (`deepsight.drive.failures`): outcomes from hand-made records, traces
and plan logs in the evaluator's layout."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from deepsight.conventions import LEFT, RIGHT
from deepsight.drive.failures import (
    APPROACH_M,
    OUTCOMES,
    failure_table,
    main,
    plan_kind,
    summarise,
    turn_cut,
)
from deepsight.geometry import to_world
from deepsight.sim.records import result_path, save_name
from deepsight.sim.replay import default_configs
from deepsight.sim.routes import RouteSpec
from deepsight.sim.world import World
from tests.b2d_records import make_record


def _jsonl(path: Path, rows: list[dict]) -> None:
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def _route(out: Path, route: RouteSpec, rec: dict, trace: list[dict] | None, preds: list[dict] | None) -> None:
    d = out / "metric" / save_name(route)
    d.mkdir(parents=True)
    (d / "route.json").write_text(json.dumps(asdict(route)))
    if trace is not None:
        _jsonl(d / "trace.jsonl", trace)
    if preds is not None:
        _jsonl(d / "predictions.jsonl", preds)
    result_path(out, route).parent.mkdir(parents=True, exist_ok=True)
    result_path(out, route).write_text(json.dumps({"_checkpoint": {"records": [rec]}}))


def _plan(t: float, speed: float, ahead: float) -> dict:
    return {"t": t, "speed": speed, "waypoints": [[ahead / 4 * k, 0.0] for k in range(1, 5)]}


def _trace(n: int, hit_at: int | None = None, key: str = "collisions_vehicle") -> list[dict]:
    return [{"t": i / 10, "x": 0.0, "y": 0.0, "infractions": [{"key": key, "message": "hit"}] if i == hit_at else []}
            for i in range(n)]


@pytest.fixture()
def eval_dir(tmp_path: Path) -> Path:
    out = tmp_path / "r_eval"
    blocked = "Failed - Agent got blocked"
    _route(out, RouteSpec(1, "HardBreakRoute", 1), make_record(1, "HardBreakRoute"), _trace(5), [_plan(0, 0, 3)])
    # hit at t = 3 s, then at rest: three plans go, one holds; the two replans of the 2 s
    # before it drive 6.0 and 0.1 m/s and plan 6.0 and 2.5 m/s, the first with a head's 4.0;
    # the hazard head's agent-ahead probability peaks at 0.7 there (the red light's 0.9 is not it)
    _route(out, RouteSpec(2, "ParkedObstacle", 2),
           make_record(2, "ParkedObstacle", 40.0, blocked, {"collisions_vehicle": ["hit"]}),
           _trace(40, hit_at=30),
           [_plan(0.5, 9.0, 20), {**_plan(2.0, 6.0, 12), "head_speed": 4.0, "hazards": [0.7, 0.0]},
            {**_plan(3.0, 0.1, 5), "hazards": [0.2, 0.9]}, _plan(3.5, 0.0, 5), _plan(4.0, 0.0, 0.2), _plan(4.5, 0.0, 8)])
    # no collision; it moved, stopped (hold), moved again, and ends creeping at rest
    _route(out, RouteSpec(3, "SignalizedJunctionLeftTurn", 3),
           make_record(3, "SignalizedJunctionLeftTurn", 30.0, blocked), _trace(50),
           [_plan(1.0, 0.0, 0.1), _plan(1.5, 5.0, 9), _plan(2.0, 0.2, 1.0), _plan(2.5, 0.0, 1.5),
            _plan(3.0, 0.0, 0.3)])
    # blocked with neither trace nor plans (another agent's folder): counted, not dropped
    _route(out, RouteSpec(4, "ConstructionObstacle", 4), make_record(4, "ConstructionObstacle", 20.0, blocked),
           None, None)
    _route(out, RouteSpec(5, "AccidentTwoWays", 5), make_record(
        5, "AccidentTwoWays", 60.0, "Failed - Agent deviated from the route", {"route_dev": ["left"]}), _trace(3), [])
    return out


def test_plan_kind_thresholds() -> None:
    assert [plan_kind([[0, 0], [x, 0]]) for x in (0.4, 0.5, 1.9, 2.0, 2.1)] == \
        ["hold", "hold", "creep", "creep", "go"]
    assert plan_kind([]) == "hold"


def test_outcomes_per_route(eval_dir: Path) -> None:
    t = failure_table([eval_dir]).set_index("route_id")
    assert t["outcome"].to_dict() == {
        "RouteScenario_1_rep0": "success", "RouteScenario_2_rep0": "blocked_collision",
        "RouteScenario_3_rep0": "blocked_creep", "RouteScenario_4_rep0": "blocked_unread",
        "RouteScenario_5_rep0": "deviated"}
    r2 = t.loc["RouteScenario_2_rep0"]
    assert r2["first_collision"] == "vehicle" and r2["collision_t"] == pytest.approx(3.0)
    assert r2["rest_replans"] == 4 and r2["rest_go_%"] == pytest.approx(75.0)
    assert (r2["v_before"], r2["plan_v_before"], r2["head_v_before"]) == pytest.approx((3.05, 4.25, 4.0))
    assert r2["hazard_before"] == pytest.approx(0.7)
    assert t.loc["RouteScenario_3_rep0", ["v_before", "plan_v_before", "head_v_before", "hazard_before"]].isna().all()
    assert t.loc["RouteScenario_4_rep0", "unread"] == "trace.jsonl,predictions.jsonl"
    assert pd.isna(t.loc["RouteScenario_3_rep0", "first_collision"])


def test_summary_counts_every_route(eval_dir: Path, capsys) -> None:
    s = summarise(failure_table([eval_dir])).iloc[0]
    assert s["routes"] == 5 and sum(int(s[o]) for o in OUTCOMES) == 5
    assert (s["success"], s["blocked_collision"], s["blocked_creep"], s["blocked_unread"], s["deviated"]) == (1, 1, 1, 1, 1)
    assert s["rest_go_%"] == pytest.approx(75.0) and s["unread"] == 1
    assert s["v_before"] == pytest.approx(3.05) and s["plan_v_before"] == pytest.approx(4.25)  # the one collided route
    assert s["hazard_before"] == pytest.approx(0.7) and s["warned"] == 1
    csv = eval_dir.parent / "routes.csv"
    assert main([str(eval_dir), "--csv", str(csv), "--by-scenario"]) == 0
    assert "blocked_collision" in capsys.readouterr().out
    assert len(csv.read_text().splitlines()) == 6


def test_not_an_evaluation_folder(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="no results folder"):
        main([str(tmp_path)])


@pytest.mark.parametrize(("name", "bad", "message"), [
    ("predictions.jsonl", '{"t": 9.0, "waypoints": [[1, 0]]}', "row 3 lacks speed"),
    ("trace.jsonl", '{"t": 9.0, "infractions": []}', "row 3 lacks the ego's x, y")])
def test_a_bad_row_names_its_file_and_row(eval_dir: Path, name: str, bad: str, message: str) -> None:
    f = next(eval_dir.glob(f"metric/*_3_*/{name}"))
    rows = f.read_text().splitlines()
    f.write_text("\n".join([*rows[:2], bad, *rows[2:]]) + "\n")
    with pytest.raises(SystemExit, match=rf"{f}: {message}"):
        main([str(eval_dir)])


@pytest.mark.parametrize(("scenario", "seed", "turn"), [("SignalizedJunctionLeftTurn", 0, LEFT),
                                                       ("VanillaSignalizedTurnEncounterRedLight", 1, RIGHT)])
def test_turn_cut_is_the_offset_toward_the_turn_before_the_junction(scenario: str, seed: int, turn: int) -> None:
    world = World(default_configs()[0])
    route = RouteSpec(7, scenario, seed)
    world.reset(route)
    j = int(np.nonzero(np.isin(world.route_cmds, (LEFT, RIGHT)))[0][0])
    assert world.route_cmds[j] == turn
    side = 1.0 if turn == RIGHT else -1.0
    f = world.frame_route
    k = np.nonzero((f.s > f.s[j] - APPROACH_M + 5) & (f.s < f.s[j] - 5))[0]  # the straight approach

    def offset(r: float) -> np.ndarray:  # the approach's route points, r m to the ego's right
        return np.array([to_world(np.array([0.0, r]), *f.points[i], f.heading[i]) for i in k])

    assert turn_cut(world, route, offset(0.0)) == pytest.approx(0.0, abs=0.01)  # on the route: no cut
    assert turn_cut(world, route, offset(side * 2.5)) == pytest.approx(2.5, abs=0.01)  # toward the turn
    assert turn_cut(world, route, offset(-side * 2.5)) == 0.0  # away from it is not a cut
    assert turn_cut(world, route, None) is None
    assert turn_cut(world, RouteSpec(8, "HardBreakRoute", 0), offset(0.0)) is None  # no turn on the route

