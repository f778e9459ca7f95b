"""Where an evaluation's points go: how each route ended, read from its record, its
`trace.jsonl` and its `predictions.jsonl`.

    python -m deepsight.drive.failures EVAL_DIR [EVAL_DIR ...] [--csv FILE] [--routes]

Each route gets one outcome, the first that applies:

- `success`: Bench2Drive's success (completed, no infraction but minimum speed);
- `completed`: completed, with infractions;
- `blocked_collision`: "Agent got blocked" after a collision (the world stops a hit traffic
  vehicle for good and the ego never reverses, so a collision usually ends the route);
- `blocked_go` / `blocked_creep` / `blocked_hold`: blocked with no collision, by what the
  plans said at rest over the final stretch at rest (the most frequent of: the 2 s
  waypoint more than `GO_M` ahead; between `HOLD_M` and `GO_M`, which the follower holds
  at rest; within `HOLD_M`);
- `deviated`: left the route; `other`: any other failed status (named in `status`).

`v_before`, `plan_v_before`, `head_v_before`: over the replans of the `BEFORE_S` before
the first collision, the mean of the ego's speed, of the plan's speed (what the follower
drives at, `deepsight.geometry.plan_speed`) and of the target-speed head's (`head_speed`,
model.speed_head): did the policy slow down for what it hit? `hazard_before`: the largest
"agent ahead" probability of the hazard head (model.hazard_head) over the same replans:
did it see what it hit? The summary gives their means over the routes with a collision,
and `warned`, how many of them had `hazard_before` >= 0.5.

`rest_go_%` is the share of the replans at rest after the first collision whose plan
goes (ends more than `GO_M` ahead): a plan that drives on into what it hit.

`turn_cut_m` (routes that turn at a junction): the ego's largest offset from the route
toward the turn's side over the `APPROACH_M` of route before the junction, where the
route still runs straight on (`RouteFrame.project`, positive toward the turn): how early
the policy cuts the corner. The expert and constant speed keep it near 0; a policy that
turns before the junction runs onto the shoulder and into the corner's light pole or
sign (layout collisions). The summary gives its mean over the turning routes and how
many of them exceed `CUT_M`. Routes
without a trace or predictions (another agent, an older folder) still get an outcome
from the record where it suffices; what could not be read is counted in `unread`, never
dropped.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from deepsight.atomic import write_text_atomic
from deepsight.conventions import LEFT, RIGHT
from deepsight.data.label_stats import show
from deepsight.geometry import plan_speed
from deepsight.metrics.bench2drive import is_success, scenario_type
from deepsight.sim.replay import ReplayError, default_configs, find_routes, read_jsonl
from deepsight.sim.routes import RouteSpec
from deepsight.sim.world import World

COLLISIONS = ("collisions_vehicle", "collisions_layout", "collisions_pedestrian")
REST_MPS = 0.5  # below this the ego is at rest (as label_stats' standstill)
GO_M, HOLD_M = 2.0, 0.5  # the 2 s waypoint's distance ahead that pulls away / holds
BEFORE_S = 2.0  # the window before a first collision whose speeds the table reports
APPROACH_M, CUT_M = 40.0, 1.0  # the route before a turn's junction that turn_cut_m reads; "cut" above this
SPEEDS_BEFORE = ("v_before", "plan_v_before", "head_v_before")
WARN_P = 0.5  # hazard_before at or above this counts the route as `warned`
OUTCOMES = ("success", "completed", "blocked_collision", "blocked_go", "blocked_creep", "blocked_hold",
            "blocked_unread", "deviated", "other")
PLAN_KEYS = ("t", "speed", "waypoints")  # what each predictions.jsonl row must hold here
COLUMNS = ["eval", "route_id", "scenario", "outcome", "status", "first_collision", "collision_t",
           *SPEEDS_BEFORE, "hazard_before", "rest_replans", "rest_go_%", "turn_cut_m", "unread"]


def plan_kind(waypoints: Sequence[Sequence[float]]) -> str:
    """go | creep | hold, from how far ahead the plan's last waypoint lies."""
    ahead = float(waypoints[-1][0]) if len(waypoints) else 0.0
    return "go" if ahead > GO_M else "creep" if ahead > HOLD_M else "hold"


def first_collision(trace: list[dict]) -> tuple[str | None, float | None]:
    """The kind (vehicle | layout | pedestrian) and time of the first collision in a trace."""
    for row in trace:
        for inf in row.get("infractions") or []:
            if inf.get("key") in COLLISIONS:
                return str(inf["key"]).removeprefix("collisions_"), float(row["t"])
    return None, None


def _final_rest(preds: list[dict]) -> list[dict]:
    """The replans of the last stretch at rest (empty when the route ends moving)."""
    start = len(preds)
    while start > 0 and float(preds[start - 1]["speed"]) < REST_MPS:
        start -= 1
    return preds[start:]


def speeds_before(preds: list[dict], t_col: float | None, dt: float = 0.5) -> dict[str, float | None]:
    """SPEEDS_BEFORE (means) and hazard_before (the largest "agent ahead" probability) over
    the replans in [t_col - BEFORE_S, t_col]; None without any, or without the head's
    output for head_v_before and hazard_before."""
    before = [p for p in preds if t_col is not None and t_col - BEFORE_S <= float(p["t"]) <= t_col]
    heads = [float(p["head_speed"]) for p in before if p.get("head_speed") is not None]
    seen = [float(p["hazards"][0]) for p in before if p.get("hazards")]  # HAZARDS' order: agent_ahead first
    values = ([float(p["speed"]) for p in before],
              [float(plan_speed(np.asarray(p["waypoints"], float).reshape(-1, 2), dt)) for p in before], heads)
    return {**{k: round(float(np.mean(v)), 2) if v else None for k, v in zip(SPEEDS_BEFORE, values, strict=True)},
            "hazard_before": round(max(seen), 3) if seen else None}


def turn_cut(world: World, route: RouteSpec, xy: np.ndarray | None) -> float | None:
    """`turn_cut_m` of the module docstring for the ego positions `xy` [N, 2] of a route's
    trace (None: the route has no turn, or there is no trace)."""
    world.reset(route)
    turns = np.nonzero(np.isin(world.route_cmds, (LEFT, RIGHT)))[0]
    if xy is None or not len(turns):
        return None
    frame, j = world.frame_route, int(turns[0])
    side = 1.0 if int(world.route_cmds[j]) == RIGHT else -1.0  # RouteFrame's r is positive to the right
    s, r, _ = frame.project(xy)
    near = (s >= frame.s[j] - APPROACH_M) & (s < frame.s[j])
    return round(max(0.0, float((side * r[near]).max())), 2) if near.any() else 0.0


def trace_positions(trace: list[dict], path: Path) -> np.ndarray:
    """The ego's (x, y) [N, 2] per trace row; a row without them names file and row."""
    try:
        return np.array([[float(row["x"]), float(row["y"])] for row in trace]).reshape(-1, 2)
    except (KeyError, TypeError, ValueError):
        n = next(i for i, row in enumerate(trace, 1) if not isinstance(row, dict) or "x" not in row or "y" not in row)
        raise ReplayError(f"{path}: row {n} lacks the ego's x, y (a trace row has them)") from None


def read_plans(path: Path) -> list[dict]:
    """predictions.jsonl's rows, each checked for PLAN_KEYS: a bad row names file and line."""
    rows = read_jsonl(path)
    for n, row in enumerate(rows, 1):
        missing = [k for k in PLAN_KEYS if not isinstance(row, dict) or k not in row]
        if missing:
            raise ReplayError(f"{path}: row {n} lacks {', '.join(missing)} (a predictions.jsonl row has "
                              f"{', '.join(PLAN_KEYS)})")
    return rows


def route_outcome(rec: dict[str, Any], metric_dir: Path, route: RouteSpec | None = None,
                  world: World | None = None) -> dict[str, Any]:
    """One row of the module docstring's table for one route record (`turn_cut_m` needs
    the route and a world to lay it out in)."""
    trace_f, preds_f = metric_dir / "trace.jsonl", metric_dir / "predictions.jsonl"
    trace = read_jsonl(trace_f) if trace_f.is_file() else None
    preds = read_plans(preds_f) if preds_f.is_file() else None
    unread = [f.name for f, rows in ((trace_f, trace), (preds_f, preds)) if rows is None]
    kind, t_col = first_collision(trace) if trace is not None else (None, None)
    if trace is None and any(rec["infractions"].get(k) for k in COLLISIONS):
        kind = "unknown (no trace)"
    rest = [p for p in preds or [] if t_col is not None and float(p["t"]) >= t_col and float(p["speed"]) < REST_MPS]
    go = [plan_kind(p["waypoints"]) == "go" for p in rest]
    status = str(rec["status"])
    if is_success(rec):
        outcome = "success"
    elif status in ("Completed", "Perfect"):
        outcome = "completed"
    elif "blocked" in status:
        if kind is not None:
            outcome = "blocked_collision"
        elif preds is None:
            outcome = "blocked_unread"
        else:
            kinds = [plan_kind(p["waypoints"]) for p in _final_rest(preds)]
            top = max(("go", "creep", "hold"), key=kinds.count) if kinds else "go"
            outcome = f"blocked_{top}"
    elif "deviated" in status:
        outcome = "deviated"
    else:
        outcome = "other"
    return {"route_id": rec["route_id"], "scenario": scenario_type(rec), "outcome": outcome, "status": status,
            "first_collision": kind, "collision_t": t_col, **speeds_before(preds or [], t_col), "rest_replans": len(rest),
            "rest_go_%": round(100.0 * float(np.mean(go)), 1) if go else None,
            "turn_cut_m": None if route is None or world is None else turn_cut(
                world, route, None if trace is None else trace_positions(trace, trace_f)),
            "unread": ",".join(unread)}


def failure_table(eval_dirs: Sequence[str | Path]) -> pd.DataFrame:
    """One row per route of every evaluation folder (the module docstring's columns)."""
    rows = []
    world = World(default_configs()[0])  # lays the routes out: their geometry is the scenarios', not the sim settings'
    for d in eval_dirs:
        d = Path(d)
        for route, rec in find_routes(d):
            rows.append({"eval": d.name, **route_outcome(rec, d / "metric" / str(rec.get("save_name")), route, world)})
    return pd.DataFrame(rows, columns=COLUMNS)


def summarise(table: pd.DataFrame) -> pd.DataFrame:
    """Routes per outcome for each evaluation folder (every outcome a column, zeros kept)."""
    counts = pd.crosstab(table["eval"], table["outcome"]).reindex(columns=list(OUTCOMES), fill_value=0)
    counts["routes"] = counts.sum(axis=1)
    after = table[table["outcome"] == "blocked_collision"]
    rest, go = after.groupby("eval")["rest_replans"].sum(), after.assign(
        n_go=after["rest_replans"] * after["rest_go_%"].fillna(0) / 100).groupby("eval")["n_go"].sum()
    counts["rest_go_%"] = (100 * go / rest.where(rest > 0)).round(1).reindex(counts.index)
    for k in (*SPEEDS_BEFORE, "hazard_before"):  # over the routes with a collision (and replans before it)
        counts[k] = pd.to_numeric(table[k]).groupby(table["eval"]).mean().round(2).reindex(counts.index)
    counts["warned"] = (pd.to_numeric(table["hazard_before"]) >= WARN_P).groupby(table["eval"]).sum().reindex(
        counts.index)
    cut = pd.to_numeric(table["turn_cut_m"])
    counts["turn_cut_m"] = cut.groupby(table["eval"]).mean().round(2).reindex(counts.index)
    counts[f"cut>{CUT_M:g}m"] = (cut > CUT_M).groupby(table["eval"]).sum().reindex(counts.index)
    counts["unread"] = table.groupby("eval")["unread"].apply(lambda s: int((s != "").sum()))
    return counts.reset_index()


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deepsight.drive.failures", description=__doc__.split("\n\n")[0])
    ap.add_argument("eval_dirs", nargs="+", type=Path, help="evaluation folders (python -m deepsight.evaluate out=...)")
    ap.add_argument("--csv", type=Path, help="write the per-route table here")
    ap.add_argument("--routes", action="store_true", help="print the per-route table too")
    ap.add_argument("--by-scenario", action="store_true", help="print routes per (scenario, outcome) too")
    a = ap.parse_args(argv)
    try:
        table = failure_table(a.eval_dirs)
    except ReplayError as e:
        raise SystemExit(f"error: {e}") from e
    if a.routes:
        show(table, None)
    if a.by_scenario:
        show(pd.crosstab([table["eval"], table["scenario"]], table["outcome"]).reset_index(), None)
    show(summarise(table), None, f"outcomes as in `python -m deepsight.drive.failures --help`; "
                                  f"rest_go_%: replans at rest after a collision whose plan ends > {GO_M} m ahead; "
                                  f"*v_before: mean speeds (m/s) over the {BEFORE_S:g} s before a first collision; "
                                  f"hazard_before: the hazard head's largest p(agent ahead) there (warned: >= {WARN_P:g}); "
                                  f"turn_cut_m: mean over the turning routes of the largest offset toward the turn "
                                  f"in the {APPROACH_M:g} m before the junction")
    if a.csv:
        write_text_atomic(a.csv, table.to_csv(index=False))
        print(f"wrote {a.csv} (one row per route)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
