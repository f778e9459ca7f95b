"""python -m deepsight.metrics RESULTS [--metric-dir DIR] [--routes N] [--junctions FILE] [--out FILE]"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from deepsight.metrics.bench2drive import (
    EXPECTED_ROUTES,
    ResultsError,
    compute_metrics,
    format_table,
    load_results,
)
from deepsight.metrics.comfort import MetricInfoError


def default_out(results: Path) -> Path:
    """Where the JSON of every figure goes unless --out says otherwise."""
    if results.is_dir():
        return results / "results.metrics.json"
    return results.with_name(results.stem + ".metrics.json")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m deepsight.metrics",
        description="Bench2Drive closed-loop metrics of a merged results JSON or a folder of per-route JSONs.",
    )
    ap.add_argument("results", type=Path, help="merged results JSON, or a folder of per-route result JSONs")
    ap.add_argument("--metric-dir", type=Path, help="folder with <save_name>/metric_info.json per route (Comfortness)")
    ap.add_argument("--routes", type=int, default=EXPECTED_ROUTES, help="expected route count (default 220)")
    ap.add_argument("--junctions", type=Path, help="JSON mapping route id -> junction fraction (Traffic Signs)")
    ap.add_argument("--out", type=Path, help="where to write the JSON of every figure")
    a = ap.parse_args(argv)
    try:
        results = load_results(a.results)
        m = compute_metrics(results, expected_routes=a.routes, metric_dir=a.metric_dir, junctions=a.junctions)
    except (ResultsError, MetricInfoError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(format_table(m, title=f"Bench2Drive metrics: {a.results}"))
    out = a.out or default_out(a.results)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(m.to_dict(), indent=2))
    print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
