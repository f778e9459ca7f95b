"""Bench2Drive closed-loop metrics, computed exactly by the benchmark's definitions.

Input: a merged results JSON (`{"_checkpoint": {"records": [...]}, ...}`) or a folder of
per-route result JSONs, merged as Bench2Drive's merge script does. Definitions:

- Driving Score = sum of route `score_composed` / expected routes (missing routes are 0).
- Route Completion = sum of `score_route` / expected routes (missing routes are 0).
- Infraction Score = mean `score_penalty` over the evaluated routes (a missing route
  has no penalty to average; the count of missing routes is reported beside it).
- Success Rate = routes with status Completed/Perfect and every infraction list empty
  except `min_speed_infractions`, / expected routes, in percent.
- Efficiency = per route, the mean X of its "Average speed is X% ..." messages with
  X > 1000 dropped; then the mean over routes that keep at least one message. Routes
  with no message, and routes whose every message exceeds 1000, are counted and named.
- Comfortness = mean over routes of `comfort.route_comfort`, x 100, from
  `<metric_dir>/<save_name>/metric_info.json`. Routes without a usable log are counted
  and named; the figure is over the routes that have one.
- Multi-Ability = success rate over the evaluated routes of each ability's scenario
  types (a route can count for several); Traffic Signs counts each of its routes twice,
  the second time as a success when RC/100 exceeds the route's junction fraction with no
  stop or red-light infraction. The junction fraction comes from `meta.junction_fraction`
  of the record or from a `--junctions` file; when any Traffic Signs route lacks it the
  ability is reported as not computable, and so is the mean.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from deepsight.metrics.comfort import MetricInfoError, load_metric_info, route_comfort

EXPECTED_ROUTES = 220
EFFICIENCY_CAP = 1000.0

INFRACTION_KEYS = (
    "collisions_layout",
    "collisions_pedestrian",
    "collisions_vehicle",
    "red_light",
    "stop_infraction",
    "outside_route_lanes",
    "min_speed_infractions",
    "yield_emergency_vehicle_infractions",
    "scenario_timeouts",
    "route_dev",
    "vehicle_blocked",
    "route_timeout",
)
SUCCESS_STATUS = ("Completed", "Perfect")
# Bench2Drive's penalty factor per infraction event (`outside_route_lanes` scales with
# the percentage of the route driven outside; the minimum-speed penalty is not applied).
PENALTIES = {
    "collisions_pedestrian": 0.5,
    "collisions_vehicle": 0.6,
    "collisions_layout": 0.65,
    "red_light": 0.7,
    "stop_infraction": 0.8,
    "scenario_timeouts": 0.7,
    "yield_emergency_vehicle_infractions": 0.7,
}
SPEED_MSG = re.compile(r"^Average speed is (\d+(?:\.\d+)?)% of the surrounding traffic's one$")

_JUNCTION_TYPES = (
    "NonSignalizedJunctionLeftTurn",
    "NonSignalizedJunctionRightTurn",
    "NonSignalizedJunctionLeftTurnEnterFlow",
    "SignalizedJunctionLeftTurn",
    "SignalizedJunctionRightTurn",
    "SignalizedJunctionLeftTurnEnterFlow",
)
ABILITIES: dict[str, tuple[str, ...]] = {
    "Merging": (
        "CrossingBicycleFlow", "EnterActorFlow", "HighwayExit", "HighwayCutIn",
        "InterurbanActorFlow", "InterurbanAdvancedActorFlow", "MergerIntoSlowTraffic",
        "MergerIntoSlowTrafficV2", "ParkingExit", "SequentialLaneChange", *_JUNCTION_TYPES,
    ),
    "Overtaking": (
        "Accident", "AccidentTwoWays", "ConstructionObstacle", "ConstructionObstacleTwoWays",
        "HazardAtSideLane", "HazardAtSideLaneTwoWays", "ParkedObstacle",
        "ParkedObstacleTwoWays", "VehicleOpensDoorTwoWays",
    ),
    "Emergency_Brake": (
        "BlockedIntersection", "DynamicObjectCrossing", "HardBreakRoute",
        "OppositeVehicleTakingPriority", "OppositeVehicleRunningRedLight", "ParkingCutIn",
        "PedestrianCrossing", "ParkingCrossingPedestrian", "StaticCutIn",
        "VehicleTurningRoute", "VehicleTurningRoutePedestrian", "ControlLoss",
    ),
    "Give_Way": ("InvadingTurn", "YieldToEmergencyVehicle"),
    "Traffic_Signs": (
        "BlockedIntersection", "OppositeVehicleTakingPriority", "OppositeVehicleRunningRedLight",
        "PedestrianCrossing", "VehicleTurningRoute", "VehicleTurningRoutePedestrian",
        "EnterActorFlow", "CrossingBicycleFlow", *_JUNCTION_TYPES, "T_Junction",
        "VanillaNonSignalizedTurn", "VanillaSignalizedTurnEncounterGreenLight",
        "VanillaSignalizedTurnEncounterRedLight", "VanillaNonSignalizedTurnEncounterStopsign",
    ),
}
# Files a results folder may hold that are not per-route results (reported, not read).
_NOT_ROUTE_FILES = ("merged.json",)
_OUTPUT_SUFFIX = ".metrics.json"


class ResultsError(ValueError):
    """A results file or record that cannot be scored; the message names it."""


@dataclass
class Results:
    """Records loaded from a file or merged from a folder, each tagged with its source."""

    records: list[dict[str, Any]]
    sources: list[str]
    notes: list[str] = field(default_factory=list)


def _check_record(rec: Any, where: str) -> None:
    if not isinstance(rec, dict):
        raise ResultsError(f"{where}: a record must be an object, got {type(rec).__name__}")
    rid = rec.get("route_id", "?")
    missing = [k for k in ("route_id", "scenario_name", "status", "infractions", "scores") if k not in rec]
    inf = rec.get("infractions")
    if isinstance(inf, dict):
        missing += [f"infractions.{k}" for k in INFRACTION_KEYS if k not in inf]
        bad = [k for k, v in inf.items() if not isinstance(v, list)]
        if bad:
            raise ResultsError(f"{where} ({rid}): infraction entries are not lists: {bad}")
    elif inf is not None:
        raise ResultsError(f"{where} ({rid}): 'infractions' must be an object")
    scores = rec.get("scores")
    if isinstance(scores, dict):
        missing += [f"scores.{k}" for k in ("score_route", "score_penalty", "score_composed") if k not in scores]
        bad = [k for k, v in scores.items() if k.startswith("score_") and not isinstance(v, int | float)]
        if bad:
            raise ResultsError(f"{where} ({rid}): scores are not numbers: {bad}")
    elif scores is not None:
        raise ResultsError(f"{where} ({rid}): 'scores' must be an object")
    if missing:
        raise ResultsError(f"{where} ({rid}): missing required keys {missing}")


def _read_file(path: Path) -> list[dict[str, Any]]:
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as e:
        raise ResultsError(f"{path}: cannot read ({e})") from e
    except ValueError as e:
        raise ResultsError(f"{path}: malformed JSON ({e})") from e
    records = data.get("_checkpoint", {}).get("records") if isinstance(data, dict) else None
    if not isinstance(records, list):
        raise ResultsError(f"{path}: not a Bench2Drive results file (no _checkpoint.records list)")
    for i, rec in enumerate(records):
        _check_record(rec, f"{path}: record {i}")
    return records


def load_results(path: str | Path) -> Results:
    """Load a merged results JSON, or merge a folder of per-route result JSONs.

    In a folder, `merged.json` and our own `*.metrics.json` outputs are not read (as
    Bench2Drive's merge script skips merged.json); each skipped file is noted. A route id
    that appears twice is an error that names both places.
    """
    path = Path(path)
    notes: list[str] = []
    if path.is_dir():
        files = sorted(path.glob("*.json"))
        skipped = [f for f in files if f.name in _NOT_ROUTE_FILES or f.name.endswith(_OUTPUT_SUFFIX)]
        if skipped:
            notes.append(f"not read from the folder (merged or metric outputs): {[f.name for f in skipped]}")
        files = [f for f in files if f not in skipped]
        if not files:
            raise ResultsError(f"{path}: no per-route result JSON files in this folder")
    elif path.is_file():
        files = [path]
    else:
        raise ResultsError(f"{path}: no such results file or folder")
    records, sources, seen = [], [], {}
    for f in files:
        for i, rec in enumerate(_read_file(f)):
            where = f"{f}: record {i}"
            rid = rec["route_id"]
            if rid in seen:
                raise ResultsError(f"duplicate route id {rid!r}: {seen[rid]} and {where}")
            seen[rid] = where
            rec = {k: v for k, v in rec.items() if k != "index"}  # per-run bookkeeping only
            records.append(rec)
            sources.append(where)
    return Results(records, sources, notes)


def penalty_factor(infractions: dict[str, list[str]], outside_route_percent: float = 0.0) -> float:
    """Infraction Score of one route: the product of a factor per event."""
    factor = 1.0
    for key, value in PENALTIES.items():
        factor *= value ** len(infractions.get(key, []))
    if infractions.get("outside_route_lanes"):
        factor *= max(0.0, 1.0 - outside_route_percent / 100.0)
    return factor


def scenario_type(rec: dict[str, Any]) -> str:
    """`scenario_name` without its trailing `_<n>` (Bench2Drive's scenario type)."""
    return re.sub(r"_\d+$", "", str(rec["scenario_name"]))


def is_success(rec: dict[str, Any]) -> bool:
    if rec["status"] not in SUCCESS_STATUS:
        return False
    return all(not v for k, v in rec["infractions"].items() if k != "min_speed_infractions")


def route_efficiency(rec: dict[str, Any], where: str) -> tuple[float | None, int]:
    """(mean kept speed ratio in %, number of messages dropped for exceeding 1000%)."""
    kept, dropped = [], 0
    for msg in rec["infractions"]["min_speed_infractions"]:
        m = SPEED_MSG.match(str(msg))
        if not m:
            raise ResultsError(f"{where} ({rec['route_id']}): efficiency message not in Bench2Drive's form: {msg!r}")
        x = float(m.group(1))
        if x > EFFICIENCY_CAP:
            dropped += 1
        else:
            kept.append(x)
    return (sum(kept) / len(kept) if kept else None), dropped


@dataclass
class RouteScore:
    route_id: str
    scenario_type: str
    status: str
    route_completion: float
    infraction_score: float
    driving_score: float
    success: bool
    efficiency: float | None
    comfort: float | None
    infractions: dict[str, int]


@dataclass
class Bench2DriveMetrics:
    """Every figure of a Bench2Drive evaluation; None where a figure is not computable
    (the reason is in `not_computable`)."""

    driving_score: float
    route_completion: float
    infraction_score: float | None
    success_rate: float
    efficiency: float | None
    comfortness: float | None
    abilities: dict[str, float | None]
    ability_routes: dict[str, int]
    infraction_counts: dict[str, int]
    scenario_success: dict[str, dict[str, float | int]]
    routes_evaluated: int
    routes_expected: int
    missing_routes: int
    efficiency_routes: int
    comfort_routes: int
    not_computable: dict[str, str]
    notes: list[str]
    routes: list[RouteScore]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _load_junctions(path: Path | None) -> dict[str, float]:
    if path is None:
        return {}
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise ResultsError(f"{path}: cannot read junction fractions ({e})") from e
    if not isinstance(data, dict) or not all(isinstance(v, int | float) for v in data.values()):
        raise ResultsError(f"{path}: junction file must map route ids to fractions in [0, 1]")
    return {str(k): float(v) for k, v in data.items()}


def _junction_fraction(rec: dict[str, Any], junctions: dict[str, float]) -> float | None:
    rid = str(rec["route_id"])
    short = rid.split("_")[1] if rid.startswith("RouteScenario_") else rid
    for key in (rid, short):
        if key in junctions:
            return junctions[key]
    value = rec.get("meta", {}).get("junction_fraction")
    return float(value) if isinstance(value, int | float) else None


def compute_metrics(
    results: Results,
    expected_routes: int = EXPECTED_ROUTES,
    metric_dir: str | Path | None = None,
    junctions: str | Path | None = None,
) -> Bench2DriveMetrics:
    """Score loaded results by Bench2Drive's definitions (see the module docstring)."""
    records, notes = results.records, list(results.notes)
    n = len(records)
    if n > expected_routes:
        raise ResultsError(f"{n} records but only {expected_routes} routes expected (pass --routes)")
    missing = expected_routes - n
    if missing:
        notes.append(f"{missing} of {expected_routes} routes have no record: they count 0 in DS/RC and as failures in SR")
    junction_map = _load_junctions(Path(junctions) if junctions else None)
    not_computable: dict[str, str] = {}

    routes: list[RouteScore] = []
    no_msgs, all_dropped, dropped_total = [], [], 0
    comfort_missing, comfort_short = [], []
    for rec, where in zip(records, results.sources, strict=True):
        eff, dropped = route_efficiency(rec, where)
        dropped_total += dropped
        if not rec["infractions"]["min_speed_infractions"]:
            no_msgs.append(rec["route_id"])
        elif eff is None:
            all_dropped.append(rec["route_id"])
        comfort = None
        if metric_dir is not None:
            info_path = Path(metric_dir) / str(rec.get("save_name", rec["route_id"])) / "metric_info.json"
            if not info_path.is_file():
                comfort_missing.append(str(info_path))
            else:
                info = load_metric_info(info_path)
                try:
                    comfort = route_comfort(info)
                except MetricInfoError as e:
                    comfort_short.append(f"{info_path} ({e})")
        s = rec["scores"]
        routes.append(RouteScore(
            route_id=str(rec["route_id"]),
            scenario_type=scenario_type(rec),
            status=str(rec["status"]),
            route_completion=float(s["score_route"]),
            infraction_score=float(s["score_penalty"]),
            driving_score=float(s["score_composed"]),
            success=is_success(rec),
            efficiency=eff,
            comfort=comfort,
            infractions={k: len(v) for k, v in rec["infractions"].items()},
        ))

    if dropped_total:
        notes.append(f"{dropped_total} efficiency messages above {EFFICIENCY_CAP:.0f}% dropped")
    if no_msgs:
        notes.append(f"{len(no_msgs)} routes have no efficiency message and are not in Efficiency: {no_msgs}")
    if all_dropped:
        notes.append(f"{len(all_dropped)} routes had every efficiency message above {EFFICIENCY_CAP:.0f}% and are not in Efficiency: {all_dropped}")
    effs = [r.efficiency for r in routes if r.efficiency is not None]
    if not effs:
        not_computable["efficiency"] = "no route has an efficiency message at or below 1000%"

    comforts = [r.comfort for r in routes if r.comfort is not None]
    if metric_dir is None:
        not_computable["comfortness"] = "needs each route's metric_info.json (pass --metric-dir)"
    else:
        if comfort_missing:
            notes.append(f"{len(comfort_missing)} routes have no metric_info.json and are not in Comfortness: {comfort_missing}")
        if comfort_short:
            notes.append(f"{len(comfort_short)} routes have a metric_info.json too short to score and are not in Comfortness: {comfort_short}")
        if not comforts:
            not_computable["comfortness"] = "no route has a usable metric_info.json"

    abilities, ability_routes = _abilities(records, routes, junction_map, not_computable)

    infraction_counts = {k: sum(r.infractions.get(k, 0) for r in routes) for k in INFRACTION_KEYS}
    per_type: dict[str, list[bool]] = {}
    for r in routes:
        per_type.setdefault(r.scenario_type, []).append(r.success)
    scenario_success = {
        t: {"routes": len(v), "successes": sum(v), "success_rate": 100.0 * sum(v) / len(v)}
        for t, v in sorted(per_type.items())
    }
    return Bench2DriveMetrics(
        driving_score=sum(r.driving_score for r in routes) / expected_routes,
        route_completion=sum(r.route_completion for r in routes) / expected_routes,
        infraction_score=(sum(r.infraction_score for r in routes) / n) if n else None,
        success_rate=100.0 * sum(r.success for r in routes) / expected_routes,
        efficiency=(sum(effs) / len(effs)) if effs else None,
        comfortness=(100.0 * sum(comforts) / len(comforts)) if comforts else None,
        abilities=abilities,
        ability_routes=ability_routes,
        infraction_counts=infraction_counts,
        scenario_success=scenario_success,
        routes_evaluated=n,
        routes_expected=expected_routes,
        missing_routes=missing,
        efficiency_routes=len(effs),
        comfort_routes=len(comforts),
        not_computable=not_computable,
        notes=notes,
        routes=routes,
    )


def _abilities(
    records: list[dict[str, Any]],
    routes: list[RouteScore],
    junctions: dict[str, float],
    not_computable: dict[str, str],
) -> tuple[dict[str, float | None], dict[str, int]]:
    abilities: dict[str, float | None] = {}
    counts: dict[str, int] = {}
    for ability, types in ABILITIES.items():
        members = [(rec, r) for rec, r in zip(records, routes, strict=True) if r.scenario_type in types]
        counts[ability] = len(members)
        if not members:
            abilities[ability] = None
            not_computable[ability] = "no evaluated route of this ability"
            continue
        wins, total = sum(r.success for _, r in members), len(members)
        if ability == "Traffic_Signs":
            lacking = [r.route_id for rec, r in members if _junction_fraction(rec, junctions) is None]
            if lacking:
                abilities[ability] = None
                not_computable[ability] = (
                    f"{len(lacking)} of {len(members)} Traffic Signs routes have no junction fraction "
                    "(meta.junction_fraction or --junctions); it needs the map")
                continue
            for rec, r in members:
                passed = (r.route_completion / 100.0 > _junction_fraction(rec, junctions)
                          and not rec["infractions"]["stop_infraction"]
                          and not rec["infractions"]["red_light"])
                wins += passed
            total *= 2
        abilities[ability] = 100.0 * wins / total
    values = [abilities[a] for a in ABILITIES]
    if all(v is not None for v in values):
        abilities["mean"] = sum(values) / len(values)
    else:
        abilities["mean"] = None
        not_computable["mean"] = "needs all five abilities: " + ", ".join(a for a in ABILITIES if abilities[a] is None) + " not computable"
    return abilities, counts


def merge_records(records: list[dict[str, Any]], expected_routes: int = EXPECTED_ROUTES) -> dict[str, Any]:
    """A merged results JSON in Bench2Drive's format (as its merge script writes it)."""
    recs = sorted(records, key=lambda r: r["route_id"], reverse=True)
    for i, rec in enumerate(recs):
        _check_record(rec, f"record {i}")
    return {
        "_checkpoint": {"records": recs},
        "driving score": sum(r["scores"]["score_composed"] for r in recs) / expected_routes,
        "success rate": sum(is_success(r) for r in recs) / expected_routes,
        "eval num": len(recs),
    }


def _fmt(x: float | None, digits: int = 2) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


def format_table(m: Bench2DriveMetrics, title: str = "") -> str:
    """A readable report of every figure, with the reasons for what is missing."""
    lines = []
    if title:
        lines.append(title)
    lines.append(f"routes: {m.routes_evaluated} evaluated of {m.routes_expected} expected")
    head = ["DS", "RC", "IS", "SR(%)", "Efficiency", "Comfortness"]
    vals = [_fmt(m.driving_score), _fmt(m.route_completion), _fmt(m.infraction_score, 3),
            _fmt(m.success_rate), _fmt(m.efficiency), _fmt(m.comfortness)]
    lines += _grid(head, [vals])
    names = list(ABILITIES) + ["mean"]
    lines.append("")
    lines.append("Multi-Ability success (%)")
    lines += _grid([a.replace("_", " ") for a in names],
                   [[_fmt(m.abilities[a]) for a in names],
                    [str(m.ability_routes.get(a, "")) + (" routes" if a in m.ability_routes else "") for a in names]])
    lines.append("")
    lines.append("Infractions (events)")
    lines += _grid(["infraction", "count"], [
        [k + (" (efficiency messages, not penalised)" if k == "min_speed_infractions" else ""), str(v)]
        for k, v in m.infraction_counts.items()])
    lines.append("")
    lines.append("Success by scenario type")
    lines += _grid(["scenario type", "routes", "successes", "SR(%)"],
                   [[t, str(v["routes"]), str(v["successes"]), _fmt(v["success_rate"])]
                    for t, v in m.scenario_success.items()])
    if m.not_computable:
        lines.append("")
        lines.append("Not computable")
        lines += [f"- {k}: {v}" for k, v in m.not_computable.items()]
    if m.notes:
        lines.append("")
        lines.append("Notes")
        lines += [f"- {n}" for n in m.notes]
    return "\n".join(lines)


def _grid(head: list[str], rows: list[list[str]]) -> list[str]:
    widths = [max(len(str(c)) for c in col) for col in zip(head, *rows, strict=True)]
    out = ["  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)).rstrip()]
    out.append("  ".join("-" * w for w in widths))
    out += ["  ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    return out
