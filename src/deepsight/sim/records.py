"""A route's Bench2Drive result record and the files the closed-loop runner writes.

The record has exactly the fields of Bench2Drive's (see the module docstring of
`deepsight.metrics.bench2drive`): `route_id` "RouteScenario_<id>_rep0", `scenario_name`
"<Type>_1", `weather_id` (a string), `save_name`, `town_name` "Embedded", `status`,
`num_infractions` (every message, the efficiency ones included, as Bench2Drive counts),
`infractions`, `scores{score_route, score_penalty, score_composed}`,
`meta{route_length, duration_game, duration_system}` plus, for routes of a Traffic Signs
type, `meta.junction_fraction` (the route fraction at the junction entry + 8 m, which the
metric module reads). Penalties and success come from `deepsight.metrics.bench2drive`.

Status: "Failed - <reason>" when a criterion ended the route (blocked, timed out,
deviated), else "Completed" at 100 % route completion, "Perfect" when completed without a
single message of any kind, and "Failed" when the route was stopped early.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from deepsight.atomic import write_json_atomic
from deepsight.metrics.bench2drive import ABILITIES, INFRACTION_KEYS, penalty_factor
from deepsight.sim.routes import RouteSpec

if TYPE_CHECKING:
    from deepsight.sim.world import World

JUNCTION_MARGIN_M = 8.0  # Bench2Drive: first junction waypoint + 8 (1 m waypoints)


def route_id(route: RouteSpec) -> str:
    return f"RouteScenario_{route.id}_rep0"


def scenario_name(route: RouteSpec) -> str:
    return f"{route.scenario}_1"


def save_name(route: RouteSpec) -> str:
    """Bench2Drive's `<route_id>_<town>_<scenario>_<weather>` (without its wall-clock
    suffix, so that a re-run finds the same folder)."""
    return f"{route_id(route)}_{route.town}_{scenario_name(route)}_{route.weather}"


def build_record(w: World) -> dict[str, Any]:
    """The Bench2Drive record of the route `w` ran (once `w.done`: a record closes the
    route's criteria)."""
    if not w.done:
        raise RuntimeError(f"{w.route}: the route is still running (step until world.done, or world.finish())")
    mon = w.monitor
    mon.finalize(w)
    route = w.route
    infractions = {k: list(mon.events[k]) for k in INFRACTION_KEYS}
    rc = mon.completion()
    penalty = penalty_factor(infractions, mon.outside_percent())
    score_route = round(rc, 2)
    status = w.status if w.status != "Started" else mon.status(stopped="Failed")
    n = sum(len(v) for v in infractions.values())
    if status == "Completed" and n == 0:
        status = "Perfect"
    meta: dict[str, Any] = {
        "route_length": round(mon.length, 3),
        "duration_game": round(w.t, 3),
        "duration_system": round(w.wall_s, 3),
    }
    if route.scenario in ABILITIES["Traffic_Signs"]:
        js = w.scenario.junction_s
        if js is None:
            raise ValueError(f"{route.scenario}: a Traffic Signs scenario must set junction_s")
        meta["junction_fraction"] = round(min(1.0, (js + JUNCTION_MARGIN_M) / mon.length), 6)
    return {
        "route_id": route_id(route),
        "scenario_name": scenario_name(route),
        "weather_id": str(route.weather),
        "save_name": save_name(route),
        "town_name": route.town,
        "status": status,
        "num_infractions": n,
        "infractions": infractions,
        "scores": {
            "score_route": score_route,
            "score_penalty": round(penalty, 6),
            "score_composed": round(max(score_route * penalty, 0.0), 6),
        },
        "meta": meta,
    }


def result_path(out_dir: str | Path, route: RouteSpec) -> Path:
    return Path(out_dir) / "results" / f"{route_id(route)}.json"


def metric_info_path(out_dir: str | Path, route: RouteSpec) -> Path:
    return Path(out_dir) / "metric" / save_name(route) / "metric_info.json"


def write_route(out_dir: str | Path, route: RouteSpec, record: dict, metric_info: dict) -> Path:
    """Write `results/<route_id>.json` ({"_checkpoint": {"records": [record]}}) and
    `metric/<save_name>/metric_info.json`; the result file is written last, so its
    presence means the route is finished."""
    write_json_atomic(metric_info_path(out_dir, route), metric_info)
    path = result_path(out_dir, route)
    write_json_atomic(path, {"_checkpoint": {"records": [record]}})
    return path
