"""Keep the run records the reports are made from, so they outlive the runs folder.

    python -m deepsight.reports.keep [--runs runs] [--store reports/records]

Copies every record a table can read (`train/<run>/seed<k>/results.json`,
`reference/<agent>/results.json`, `bench/<table>/results.json`) from the runs folder into
the store, in the same layout, so `make reports` on a fresh clone (no runs, no
checkpoints, no data) rebuilds the committed tables from the committed records. A linked
run (one config under two names) is copied under both names. A record already kept is
replaced only by a different one (the newer drive or training); an unreadable one is not
copied, and is counted and named.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

from deepsight.atomic import atomic_path

PATTERNS = ("train/*/seed*/results.json", "reference/*/results.json", "bench/*/results.json")


@dataclass
class Kept:
    copied: list[str] = field(default_factory=list)  # relative paths written (new or changed)
    unchanged: int = 0
    unreadable: list[str] = field(default_factory=list)  # "path: why"

    def line(self, store: Path) -> str:
        bad = f"; {len(self.unreadable)} unreadable, not kept: {'; '.join(self.unreadable)}" if self.unreadable else ""
        return f"{store}: {len(self.copied)} records kept (new or changed), {self.unchanged} unchanged{bad}"


def keep_records(runs: Path, store: Path) -> Kept:
    """Copy the runs' table records into `store` (see the module docstring)."""
    kept = Kept()
    for pattern in PATTERNS:
        for src in sorted(Path(runs).glob(pattern)):
            rel = src.relative_to(runs)
            try:
                body = src.read_bytes()
                if not isinstance(json.loads(body), dict):
                    raise ValueError("not a JSON object")
            except (OSError, ValueError) as e:
                kept.unreadable.append(f"{src}: {e}")
                continue
            dst = store / rel
            if dst.is_file() and dst.read_bytes() == body:
                kept.unchanged += 1
                continue
            dst.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(dst) as tmp:
                tmp.write_bytes(body)
            kept.copied.append(str(rel))
    return kept


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deepsight.reports.keep", description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", default="runs", help="the runs folder the sweeps wrote (default: runs)")
    parser.add_argument("--store", default="reports/records", help="where records are kept (default: reports/records)")
    args = parser.parse_args(argv)
    kept = keep_records(Path(args.runs), Path(args.store))
    print(kept.line(Path(args.store)))
    return 1 if kept.unreadable else 0


if __name__ == "__main__":
    sys.exit(main())
