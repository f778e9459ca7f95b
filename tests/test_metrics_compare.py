"""deepsight.metrics.compare: two evaluations paired route by route (hand-made records)."""

from __future__ import annotations

import json

import pytest

from deepsight.metrics.bench2drive import ResultsError
from deepsight.metrics.compare import difference, main, pair
from tests.b2d_records import make_record


def write_eval(folder, records):
    (folder / "results").mkdir(parents=True)
    for rec in records:
        (folder / "results" / f"{rec['route_id']}.json").write_text(json.dumps({"_checkpoint": {"records": [rec]}}))
    return folder


def test_paired_difference_counts_every_route(tmp_path, capsys):
    base = write_eval(tmp_path / "a", [make_record(1, "HardBreakRoute", 50.0), make_record(2, "Accident", 100.0),
                                       make_record(3, "Accident", 20.0), make_record(9, "Accident", 10.0)])
    other = write_eval(tmp_path / "b", [make_record(1, "HardBreakRoute", 100.0), make_record(2, "Accident", 100.0),
                                        make_record(3, "Accident", 40.0), make_record(7, "Accident", 10.0)])
    p = pair(base, other)
    assert list(p.table.route_id) == [f"RouteScenario_{k}_rep0" for k in (1, 2, 3)]
    assert p.only_base == ["RouteScenario_9_rep0"] and p.only_other == ["RouteScenario_7_rep0"]
    # no infractions: DS = RC; differences +50, 0, +20
    r = difference(p.table.DS_base, p.table.DS_other)
    assert r["n"] == 3 and r["mean"] == pytest.approx(70 / 3) and (r["better"], r["worse"], r["equal"]) == (2, 0, 1)
    assert r["se"] == pytest.approx(25.166114784235834 / 3 ** 0.5)
    s = difference(p.table.success_base, p.table.success_other)
    assert s["mean"] == pytest.approx(100 / 3)  # route 1 succeeds in b only (route 2 in both)
    assert main([str(base), str(other), "--by-scenario", "--csv", str(tmp_path / "t.csv")]) == 0
    out = capsys.readouterr().out
    assert "3 routes paired" in out and "1 route(s) only in base, not compared: RouteScenario_9_rep0" in out
    assert "DS         56.67   80.00  +23.33" in out and "not resolved" in out
    assert (tmp_path / "t.csv").read_text().count("\n") == 4


def test_same_id_other_scenario_and_other_world_are_named(tmp_path, capsys):
    base = write_eval(tmp_path / "a", [make_record(1, "Accident", 50.0), make_record(2, "Accident", 50.0)])
    other = write_eval(tmp_path / "b", [make_record(1, "Accident", 60.0), make_record(2, "HardBreakRoute", 50.0)])
    with pytest.raises(ResultsError, match="RouteScenario_2_rep0 is Accident in .* but HardBreakRoute"):
        pair(base, other)
    assert main([str(base), str(other)]) == 2
    other = write_eval(tmp_path / "c", [make_record(1, "Accident", 60.0)])
    for d, hz in ((base, 10.0), (other, 20.0)):
        (d / "evaluate.json").write_text(json.dumps({"sim": {"hz": hz, "substeps": 2}, "max_steps": None}))
    assert main([str(base), str(other)]) == 0
    assert "note: driven in different worlds (sim.hz: 10.0 -> 20.0)" in capsys.readouterr().out


def test_no_common_route_is_an_error(tmp_path, capsys):
    base = write_eval(tmp_path / "a", [make_record(1, "Accident", 50.0)])
    other = write_eval(tmp_path / "b", [make_record(2, "Accident", 50.0)])
    assert main([str(base), str(other)]) == 2
    assert "no route is in both" in capsys.readouterr().err
    assert main([str(tmp_path / "missing"), str(other)]) == 2
