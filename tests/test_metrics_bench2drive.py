"""Bench2Drive metrics against real published result files and owned edge-case fixtures."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from deepsight.metrics import ResultsError, compute_metrics, load_results
from deepsight.metrics.bench2drive import merge_records, penalty_factor
from tests.b2d_records import make_record, metric_info
from tests.conftest import ROOT

FIXTURES = ROOT / "tests" / "fixtures" / "bench2drive"  # shipped with the tests (README there)

# Published Bench2Drive v0.0.3 rows (fixtures README and the paper's Tables 1-2).
PUBLISHED = {
    "UniAD-Base.json": dict(ds=45.81, sr=16.36, eff=129.21, Merging=14.10, Overtaking=17.78,
                            Emergency_Brake=21.67, Give_Way=10.00),
    "VAD.json": dict(ds=42.35, sr=15.00, eff=157.94, Merging=8.11, Overtaking=24.44,
                     Emergency_Brake=18.64, Give_Way=20.00),
}


@pytest.mark.parametrize("name", sorted(PUBLISHED))
def test_reproduces_published_numbers(name):
    m = compute_metrics(load_results(FIXTURES / name))
    want = PUBLISHED[name]
    assert m.driving_score == pytest.approx(want["ds"], abs=0.01)
    assert m.success_rate == pytest.approx(want["sr"], abs=0.01)
    assert m.efficiency == pytest.approx(want["eff"], abs=0.01)
    for ability in ("Merging", "Overtaking", "Emergency_Brake", "Give_Way"):
        assert m.abilities[ability] == pytest.approx(want[ability], abs=0.01), ability
    # The files carry no map: Traffic Signs and the mean must say so, never guess.
    assert m.abilities["Traffic_Signs"] is None and "junction" in m.not_computable["Traffic_Signs"]
    assert m.abilities["mean"] is None
    assert m.comfortness is None and "metric-dir" in m.not_computable["comfortness"]


def test_cli_prints_uniad_row(tmp_path):
    src = FIXTURES / "UniAD-Base.json"
    out = tmp_path / "m.json"
    run = subprocess.run([sys.executable, "-m", "deepsight.metrics", str(src), "--out", str(out)],
                         capture_output=True, text=True, check=True)
    for figure in ("45.81", "16.36", "129.21", "14.10", "17.78", "21.67", "10.00"):
        assert figure in run.stdout
    data = json.loads(out.read_text())
    assert data["routes_evaluated"] == 218 and data["missing_routes"] == 2
    assert data["infraction_counts"]["collisions_vehicle"] > 0
    assert len(data["routes"]) == 218


def test_folder_merges_like_bench2drive(tmp_path):
    src = FIXTURES / "UniAD-Base.json"
    records = json.loads(src.read_text())["_checkpoint"]["records"]
    for i in range(0, len(records), 50):  # four part files, as a parallel run leaves them
        part = {"_checkpoint": {"records": [dict(r, index=j) for j, r in enumerate(records[i:i + 50])]}}
        (tmp_path / f"eval_{i}.json").write_text(json.dumps(part))
    (tmp_path / "merged.json").write_text(json.dumps({"_checkpoint": {"records": records}}))
    res = load_results(tmp_path)
    assert len(res.records) == 218 and any("merged.json" in n for n in res.notes)
    m = compute_metrics(res)
    assert m.driving_score == pytest.approx(45.81, abs=0.01)
    merged = merge_records(res.records)
    assert merged["driving score"] == pytest.approx(45.813, abs=1e-3)
    assert merged["eval num"] == 218 and "index" not in merged["_checkpoint"]["records"][0]


def _write(tmp_path, records, name="r.json"):
    p = tmp_path / name
    p.write_text(json.dumps({"_checkpoint": {"records": records}}))
    return p


def test_definitions_on_owned_records(tmp_path):
    recs = [
        make_record(1, "ParkedObstacle", speeds=[100, 120]),  # success, eff 110
        make_record(2, "HardBreakRoute", infractions={"collisions_vehicle": ["hit"]}, speeds=[50]),
        make_record(3, "YieldToEmergencyVehicle", completion=40.0),  # failed, no speed message
    ]
    m = compute_metrics(load_results(_write(tmp_path, recs)), expected_routes=4)
    assert m.driving_score == pytest.approx((100 + 60 + 40) / 4)
    assert m.route_completion == pytest.approx((100 + 100 + 40) / 4)
    assert m.infraction_score == pytest.approx((1 + 0.6 + 1) / 3)
    assert m.success_rate == pytest.approx(25.0)
    assert m.efficiency == pytest.approx((110 + 50) / 2)
    assert m.abilities["Overtaking"] == 100.0 and m.abilities["Emergency_Brake"] == 0.0
    assert m.infraction_counts["collisions_vehicle"] == 1
    assert any("no efficiency message" in n and "RouteScenario_3_rep0" in n for n in m.notes)
    assert m.missing_routes == 1


def test_penalty_factor():
    inf = {"collisions_pedestrian": ["a"], "red_light": ["b", "c"], "outside_route_lanes": ["d"]}
    assert penalty_factor(inf, outside_route_percent=10) == pytest.approx(0.5 * 0.7 * 0.7 * 0.9)


def test_traffic_signs_junction_rule(tmp_path):
    recs = [
        make_record(10, "VanillaSignalizedTurnEncounterRedLight", junction_fraction=0.3),  # 2 of 2
        make_record(11, "VanillaNonSignalizedTurnEncounterStopsign", completion=50.0, junction_fraction=0.3),
        make_record(12, "VanillaSignalizedTurnEncounterRedLight", infractions={"red_light": ["ran it"]},
                    junction_fraction=0.3),
    ]
    m = compute_metrics(load_results(_write(tmp_path, recs)), expected_routes=3)
    # successes: route 10 twice; route 11 junction only (50% > 30%); route 12 neither.
    assert m.abilities["Traffic_Signs"] == pytest.approx(100 * 3 / 6)
    # a junction file overrides / supplies the fraction (here: junction beyond route 11's RC)
    jf = tmp_path / "junctions.json"
    jf.write_text(json.dumps({"11": 0.6}))
    m2 = compute_metrics(load_results(_write(tmp_path, recs)), expected_routes=3, junctions=jf)
    assert m2.abilities["Traffic_Signs"] == pytest.approx(100 * 2 / 6)


def test_comfortness_smooth_passes_oscillating_fails(tmp_path):
    recs = [make_record(1, "ParkedObstacle", speeds=[100]), make_record(2, "ParkedObstacle", speeds=[100])]
    for rec, wobble in zip(recs, (0.0, 8.0), strict=True):
        d = tmp_path / "metric" / rec["save_name"]
        d.mkdir(parents=True)
        (d / "metric_info.json").write_text(json.dumps(metric_info(100, oscillation=wobble)))
    m = compute_metrics(load_results(_write(tmp_path, recs)), expected_routes=2, metric_dir=tmp_path / "metric")
    assert [r.comfort for r in m.routes] == [1.0, 0.0]
    assert m.comfortness == pytest.approx(50.0)


def test_comfort_chunking_quirks(tmp_path):
    from deepsight.metrics.comfort import MetricInfoError, load_metric_info, route_comfort

    def info(body):
        p = tmp_path / "mi.json"
        p.write_text(json.dumps(body))
        return load_metric_info(p)

    smooth, rough = metric_info(45), metric_info(45, oscillation=8.0)
    # 45 steps -> two full chunks, the trailing 5 dropped: a violent tail does not count.
    mixed = {str(i): (smooth if i < 40 else rough)[str(i)] for i in range(45)}
    assert route_comfort(info(mixed)) == 1.0
    half = {str(i): (smooth if i < 20 else rough)[str(i)] for i in range(40)}
    assert route_comfort(info(half)) == 0.5
    assert route_comfort(info(metric_info(12))) == 1.0  # <= 20 steps: one chunk
    with pytest.raises(MetricInfoError, match="too short"):
        route_comfort(info(metric_info(2)))
    # keys are ordered numerically, not as strings ("10" after "9")
    shuffled = dict(sorted(metric_info(30).items()))
    assert len(info(shuffled)) == 30


# ---- bad input: a clear error naming the file and record, or documented handling ----

def test_malformed_json_names_file(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(ResultsError, match=r"bad\.json: malformed JSON"):
        load_results(p)


def test_missing_keys_named(tmp_path):
    rec = make_record(1, "ParkedObstacle")
    del rec["scores"]["score_composed"]
    del rec["infractions"]["red_light"]
    with pytest.raises(ResultsError, match=r"record 0 \(RouteScenario_1_rep0\).*scores.score_composed") as e:
        load_results(_write(tmp_path, [rec]))
    assert "infractions.red_light" in str(e.value)


def test_not_a_results_file(tmp_path):
    p = tmp_path / "other.json"
    p.write_text(json.dumps({"records": []}))
    with pytest.raises(ResultsError, match="no _checkpoint.records"):
        load_results(p)


def test_duplicate_route_ids_named(tmp_path):
    _write(tmp_path, [make_record(7, "ParkedObstacle")], "a.json")
    _write(tmp_path, [make_record(7, "ParkedObstacle")], "b.json")
    with pytest.raises(ResultsError, match=r"duplicate route id 'RouteScenario_7_rep0'.*a\.json.*b\.json"):
        load_results(tmp_path)


def test_efficiency_caps_and_empty_routes(tmp_path):
    recs = [
        make_record(1, "ParkedObstacle", speeds=[100, 5000]),  # 5000 dropped -> 100
        make_record(2, "ParkedObstacle", speeds=[2000, 1500]),  # all dropped -> excluded
        make_record(3, "ParkedObstacle"),  # no message -> excluded
    ]
    m = compute_metrics(load_results(_write(tmp_path, recs)), expected_routes=3)
    assert m.efficiency == pytest.approx(100.0) and m.efficiency_routes == 1
    assert any("3 efficiency messages above 1000% dropped" in n for n in m.notes)
    assert any("every efficiency message above" in n and "RouteScenario_2_rep0" in n for n in m.notes)
    only_high = [make_record(1, "ParkedObstacle", speeds=[1200])]
    m2 = compute_metrics(load_results(_write(tmp_path, only_high)), expected_routes=1)
    assert m2.efficiency is None and "efficiency" in m2.not_computable


def test_bad_efficiency_message_named(tmp_path):
    rec = make_record(1, "ParkedObstacle")
    rec["infractions"]["min_speed_infractions"] = ["Average speed is fast"]
    with pytest.raises(ResultsError, match=r"RouteScenario_1_rep0.*not in Bench2Drive's form"):
        compute_metrics(load_results(_write(tmp_path, [rec])), expected_routes=1)


def test_metric_info_missing_or_short_is_counted(tmp_path):
    recs = [make_record(i, "ParkedObstacle", speeds=[100]) for i in (1, 2, 3)]
    (tmp_path / "metric" / recs[0]["save_name"]).mkdir(parents=True)
    (tmp_path / "metric" / recs[0]["save_name"] / "metric_info.json").write_text(json.dumps(metric_info(60)))
    (tmp_path / "metric" / recs[1]["save_name"]).mkdir(parents=True)
    (tmp_path / "metric" / recs[1]["save_name"] / "metric_info.json").write_text(json.dumps(metric_info(2)))
    m = compute_metrics(load_results(_write(tmp_path, recs)), expected_routes=3, metric_dir=tmp_path / "metric")
    assert m.comfortness == 100.0 and m.comfort_routes == 1
    assert any("no metric_info.json" in n and recs[2]["save_name"] in n for n in m.notes)
    assert any("too short" in n and recs[1]["save_name"] in n for n in m.notes)


def test_metric_info_bad_step_named(tmp_path):
    rec = make_record(1, "ParkedObstacle")
    body = metric_info(30)
    del body["17"]["forward_vector"]
    d = tmp_path / "metric" / rec["save_name"]
    d.mkdir(parents=True)
    (d / "metric_info.json").write_text(json.dumps(body))
    from deepsight.metrics.comfort import MetricInfoError
    with pytest.raises(MetricInfoError, match=r"metric_info\.json: step 17: field 'forward_vector'"):
        compute_metrics(load_results(_write(tmp_path, [rec])), expected_routes=1, metric_dir=tmp_path / "metric")


def test_more_records_than_expected_is_an_error(tmp_path):
    recs = [make_record(i, "ParkedObstacle") for i in range(3)]
    with pytest.raises(ResultsError, match="--routes"):
        compute_metrics(load_results(_write(tmp_path, recs)), expected_routes=2)


def test_cli_error_exit_code(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text("[")
    run = subprocess.run([sys.executable, "-m", "deepsight.metrics", str(p)], capture_output=True, text=True)
    assert run.returncode == 2 and "bad.json" in run.stderr


@pytest.mark.parametrize("name", ["UniAD-Base.json", "VAD.json", "UniAD-Tiny.json"])
def test_shipped_fixtures_equal_the_reference_copies(name):
    from tests.conftest import shared_path

    assert (FIXTURES / name).read_bytes() == shared_path("fixtures", "bench2drive", name).read_bytes()
