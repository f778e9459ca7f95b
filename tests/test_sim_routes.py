"""Route sets: the fixed evaluation set, dev10, the training generator, and bad input."""

from __future__ import annotations

from pathlib import Path

import pytest

from deepsight.metrics.bench2drive import ABILITIES
from deepsight.sim.routes import RouteError, RouteSpec, load_routes
from deepsight.sim.scenarios import SCENARIOS, get_scenario
from deepsight.sim.scenarios.base import ScenarioError

CONF = Path(__file__).resolve().parents[1] / "conf" / "routes"


def test_scenario_names_are_bench2drive_types() -> None:
    known = {t for types in ABILITIES.values() for t in types}
    assert set(SCENARIOS) <= known
    abilities = {a for a, types in ABILITIES.items() for t in SCENARIOS if t in types}
    assert abilities == set(ABILITIES)  # every ability has at least one scenario type
    with pytest.raises(ScenarioError, match="unknown scenario type 'NoSuchScenario'"):
        get_scenario("NoSuchScenario")


def test_eval_set_covers_every_type_five_times() -> None:
    routes = load_routes(CONF / "eval.yaml")
    assert len({r.id for r in routes}) == len(routes)
    by_type: dict[str, list[RouteSpec]] = {}
    for r in routes:
        by_type.setdefault(r.scenario, []).append(r)
    assert set(by_type) == set(SCENARIOS)
    assert all(len(v) == 5 for v in by_type.values())
    assert all({r.weather for r in v} == set(range(5)) for v in by_type.values())


def test_dev10_is_a_subset_covering_all_abilities() -> None:
    dev = load_routes(CONF / "dev10.yaml")
    ev = {r.id: r for r in load_routes(CONF / "eval.yaml")}
    assert len(dev) == 10
    assert all(ev[r.id] == r for r in dev)
    for ability, types in ABILITIES.items():
        assert any(r.scenario in types for r in dev), ability


def test_train_generator_is_disjoint_from_eval() -> None:
    train = load_routes(CONF / "train.yaml")
    ev = load_routes(CONF / "eval.yaml")
    assert len(train) == 40 * len(SCENARIOS)
    assert not {r.seed for r in train} & {r.seed for r in ev}
    assert not {r.id for r in train} & {r.id for r in ev}
    assert {r.scenario for r in train} == set(SCENARIOS)


def test_load_from_a_config_mapping() -> None:
    cfg = {"name": "mine", "routes": [{"id": 7, "scenario": "HardBreakRoute", "seed": 3, "weather": 2}]}
    assert load_routes(cfg) == [RouteSpec(7, "HardBreakRoute", 3, 2, "Embedded")]


def test_errors_name_the_file_and_entry(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nroutes:\n  - {id: 1, scenario: HardBreakRoute, seed: 1}\n"
                   "  - {id: 2, scenario: FlyingCars, seed: 2}\n")
    with pytest.raises(RouteError, match=r"bad\.yaml: routes\[1\] \(id 2\): unknown scenario 'FlyingCars'"):
        load_routes(bad)
    dup = tmp_path / "dup.yaml"
    dup.write_text("name: dup\nroutes:\n  - {id: 1, scenario: HardBreakRoute, seed: 1}\n"
                   "  - {id: 1, scenario: StaticCutIn, seed: 2}\n")
    with pytest.raises(RouteError, match=r"dup\.yaml: route id 1 appears twice \(entries 0 and 1\)"):
        load_routes(dup)
    with pytest.raises(RouteError, match=r"conf/routes/x\.yaml: routes\[0\].*missing \['seed'\]"):
        load_routes({"name": "x", "routes": [{"id": 1, "scenario": "HardBreakRoute"}]})
    with pytest.raises(RouteError, match="exactly one of 'routes'"):
        load_routes({"name": "x"})
    with pytest.raises(RouteError, match="generate.scenarios: unknown scenario"):
        load_routes({"name": "g", "generate": {"scenarios": ["Nope"], "seeds_per_scenario": 1,
                                               "seed_start": 0, "id_start": 0}})
