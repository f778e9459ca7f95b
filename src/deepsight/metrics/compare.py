"""Route by route: how two closed-loop evaluations of the same routes differ.

    python -m deepsight.metrics.compare BASE OTHER [--by-scenario] [--csv FILE]

BASE and OTHER are evaluation folders (`python -m deepsight.evaluate out=...`; their
`results/` is read) or Bench2Drive results files / folders. Each route is scored by the
Bench2Drive definitions (`deepsight.metrics.bench2drive`) and the two are paired by route
id, so the route-to-route spread (most of an evaluation's variance) cancels. A route in one
and not in the other is counted and named, never dropped silently. Prints, for DS, RC and
success, the mean of OTHER - BASE over the paired routes, its standard error, the 95 %
interval (Student t over routes) and how many routes got better, worse or stayed equal;
with --by-scenario the DS difference per scenario type.

The interval is over routes of one evaluation each, not over training seeds: it says
whether OTHER drove these routes better, not whether its recipe is better (for that, the
reports' per-seed tables).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from deepsight.metrics.bench2drive import ResultsError, compute_metrics, load_results

FIGURES = ("DS", "RC", "success")


@dataclass
class Paired:
    """The per-route table (route_id, scenario, <figure>_base, <figure>_other for each
    figure) and the route ids only one side has."""

    table: pd.DataFrame
    only_base: list[str]
    only_other: list[str]


def route_scores(path: str | Path) -> pd.DataFrame:
    """One row per route of an evaluation folder or results file: id, scenario, DS, RC, success."""
    path = Path(path)
    results = path / "results" if (path / "results").is_dir() else path
    res = load_results(results)
    m = compute_metrics(res, expected_routes=len(res.records))  # a route's own scores do not depend on the count
    return pd.DataFrame([{"route_id": r.route_id, "scenario": r.scenario_type, "DS": r.driving_score,
                          "RC": r.route_completion, "success": 100.0 * r.success} for r in m.routes])


def pair(base: str | Path, other: str | Path) -> Paired:
    """Pair by route id; one id with two scenario types is not the same route: an error naming it."""
    a, b = route_scores(base), route_scores(other)
    t = a.merge(b, on="route_id", how="inner", suffixes=("_base", "_other"))
    clash = t[t.scenario_base != t.scenario_other]
    if len(clash):
        r = clash.iloc[0]
        raise ResultsError(f"{r.route_id} is {r.scenario_base} in {base} but {r.scenario_other} in {other} "
                           f"({len(clash)} such route(s)): not evaluations of the same routes")
    t = t.drop(columns="scenario_other").rename(columns={"scenario_base": "scenario"})
    return Paired(t.sort_values("route_id").reset_index(drop=True),
                  sorted(set(a.route_id) - set(b.route_id)), sorted(set(b.route_id) - set(a.route_id)))


def sim_differences(base: str | Path, other: str | Path) -> list[str]:
    """The world settings (evaluate.json `sim`, `max_steps`) in which two evaluation folders
    differ: the same route ids then need not mean the same drive. Empty when either folder
    has no evaluate.json (a results file from elsewhere)."""
    recs = []
    for p in (Path(base), Path(other)):
        f = p / "evaluate.json"
        if not f.is_file():
            return []
        try:
            d = json.loads(f.read_text())
        except ValueError as e:
            raise ResultsError(f"{f}: unreadable evaluation record ({e})") from e
        recs.append({**{f"sim.{k}": v for k, v in (d.get("sim") or {}).items()}, "max_steps": d.get("max_steps")})
    return [f"{k}: {recs[0].get(k)!r} -> {recs[1].get(k)!r}" for k in sorted(set(recs[0]) | set(recs[1]))
            if recs[0].get(k) != recs[1].get(k)]


def difference(base: pd.Series, other: pd.Series) -> dict[str, float]:
    """Mean of other - base, its standard error, the 95 % t interval, and the counts."""
    d = (other - base).to_numpy(float)
    n = len(d)
    se = float(d.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
    half = float(stats.t.ppf(0.975, n - 1) * se) if n > 1 else float("nan")
    mean = float(d.mean()) if n else float("nan")
    return {"n": n, "mean": mean, "se": se, "low": mean - half, "high": mean + half,
            "better": int((d > 1e-9).sum()), "worse": int((d < -1e-9).sum()), "equal": int((abs(d) <= 1e-9).sum())}


def verdict(row: dict[str, float]) -> str:
    if not np.isfinite(row["low"]):
        return "too few routes"
    if row["low"] > 0:
        return "better"
    if row["high"] < 0:
        return "worse"
    return "not resolved"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deepsight.metrics.compare", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("base", type=Path, help="the evaluation compared against")
    ap.add_argument("other", type=Path, help="the evaluation compared")
    ap.add_argument("--by-scenario", action="store_true", help="also the DS difference per scenario type")
    ap.add_argument("--csv", type=Path, help="write the per-route table here")
    a = ap.parse_args(argv)
    try:
        p = pair(a.base, a.other)
        sim = sim_differences(a.base, a.other)
    except ResultsError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{a.other} against {a.base}: {len(p.table)} routes paired")
    if sim:
        print(f"  note: driven in different worlds ({'; '.join(sim)})")
    for side, ids in (("only in base", p.only_base), ("only in other", p.only_other)):
        if ids:
            print(f"  {len(ids)} route(s) {side}, not compared: {', '.join(ids[:10])}{' ...' if len(ids) > 10 else ''}")
    if p.table.empty:
        print("error: no route is in both evaluations", file=sys.stderr)
        return 2
    print(f"{'figure':8s} {'base':>7s} {'other':>7s} {'diff':>7s} {'se':>6s} {'95 % interval':>17s}  "
          "better / worse / equal  verdict")
    for label in FIGURES:
        r = difference(p.table[f"{label}_base"], p.table[f"{label}_other"])
        print(f"{label:8s} {p.table[f'{label}_base'].mean():7.2f} {p.table[f'{label}_other'].mean():7.2f} "
              f"{r['mean']:+7.2f} {r['se']:6.2f} [{r['low']:+7.2f}, {r['high']:+7.2f}]  "
              f"{r['better']:6d} / {r['worse']:d} / {r['equal']:d}  {verdict(r)}")
    if a.by_scenario:
        print("\nDS by scenario type (other - base)")
        for scen, g in p.table.groupby("scenario"):
            r = difference(g["DS_base"], g["DS_other"])
            print(f"  {scen:40s} n={r['n']:3d}  {g['DS_base'].mean():6.2f} -> {g['DS_other'].mean():6.2f}  "
                  f"{r['mean']:+7.2f}  better {r['better']} / worse {r['worse']}")
    if a.csv:
        p.table.to_csv(a.csv, index=False)
        print(f"per-route table -> {a.csv}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
