"""Route sets: which scenario, seed and weather each route runs.

A route set is a YAML file (Hydra group `conf/routes/`) with either an explicit list

    name: eval
    routes:
      - {id: 1100, scenario: HardBreakRoute, seed: 1100, weather: 3}

or a generator (types x seeds, for clip collection):

    name: train
    generate:
      scenarios: all            # or a list of scenario types
      seeds_per_scenario: 20
      seed_start: 100000        # seeds seed_start + k*stride + i, ids likewise
      id_start: 100000
      stride: 1000              # per scenario type
      weathers: 5               # weather id = seed % weathers

`load_routes(cfg)` returns `RouteSpec`s; an unknown scenario, a duplicate id or a bad
entry is an error naming the file and the entry.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from deepsight.config import plain_tree


class RouteError(ValueError):
    """A route set that cannot be used; the message names the file and the entry."""


@dataclass(frozen=True)
class RouteSpec:
    """One route: a scenario type on the embedded map, seeded variation and a look."""

    id: int
    scenario: str
    seed: int
    weather: int = 0
    town: str = "Embedded"


def load_routes(cfg: Any) -> list[RouteSpec]:
    """Routes from a route-set config (dict/DictConfig as above) or a YAML file path."""
    from deepsight.sim.scenarios import SCENARIOS

    if isinstance(cfg, str | Path):
        path = Path(cfg)
        try:
            data = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as e:
            raise RouteError(f"{path}: cannot read the route set ({e})") from e
        where = str(path)
    else:
        data = plain_tree(cfg)
        where = f"conf/routes/{data.get('name', '?')}.yaml" if isinstance(data, dict) else "route set"
    if not isinstance(data, dict):
        raise RouteError(f"{where}: a route set must be a mapping with 'routes' or 'generate'")
    if ("routes" in data) == ("generate" in data):
        raise RouteError(f"{where}: give exactly one of 'routes' (a list) or 'generate' (a spec)")
    routes: list[RouteSpec] = []
    if "routes" in data:
        entries = data["routes"]
        if not isinstance(entries, list) or not entries:
            raise RouteError(f"{where}: 'routes' must be a non-empty list")
        for i, e in enumerate(entries):
            if not isinstance(e, dict):
                raise RouteError(f"{where}: routes[{i}] must be a mapping, got {e!r}")
            missing = [k for k in ("id", "scenario", "seed") if k not in e]
            extra = sorted(set(e) - {"id", "scenario", "seed", "weather", "town"})
            if missing or extra:
                raise RouteError(f"{where}: routes[{i}] {e!r}: missing {missing} / unknown keys {extra}")
            try:
                r = RouteSpec(int(e["id"]), str(e["scenario"]), int(e["seed"]), int(e.get("weather", 0)),
                              str(e.get("town", "Embedded")))
            except (TypeError, ValueError) as err:
                raise RouteError(f"{where}: routes[{i}] {e!r}: {err}") from err
            if r.scenario not in SCENARIOS:
                raise RouteError(f"{where}: routes[{i}] (id {r.id}): unknown scenario {r.scenario!r}; "
                                 f"known: {', '.join(sorted(SCENARIOS))}")
            routes.append(r)
    else:
        g = data["generate"]
        if not isinstance(g, dict):
            raise RouteError(f"{where}: 'generate' must be a mapping")
        names = g.get("scenarios", "all")
        names = sorted(SCENARIOS) if names == "all" else list(names)
        bad = [n for n in names if n not in SCENARIOS]
        if bad:
            raise RouteError(f"{where}: generate.scenarios: unknown scenario(s) {bad}; known: {', '.join(sorted(SCENARIOS))}")
        try:
            n, seed0, id0 = int(g["seeds_per_scenario"]), int(g["seed_start"]), int(g["id_start"])
            stride, weathers = int(g.get("stride", 1000)), int(g.get("weathers", 5))
        except (KeyError, TypeError, ValueError) as err:
            raise RouteError(f"{where}: generate needs integer seeds_per_scenario, seed_start, id_start ({err})") from err
        if n > stride:
            raise RouteError(f"{where}: generate.seeds_per_scenario ({n}) exceeds the stride ({stride})")
        for k, name in enumerate(names):
            for i in range(n):
                seed = seed0 + k * stride + i
                routes.append(RouteSpec(id0 + k * stride + i, name, seed, seed % max(weathers, 1)))
    seen: dict[int, int] = {}
    for i, r in enumerate(routes):
        if r.id in seen:
            raise RouteError(f"{where}: route id {r.id} appears twice (entries {seen[r.id]} and {i})")
        seen[r.id] = i
    return routes
