"""`python -m deepsight.reports [--sweeps sweeps] [--runs runs] [--out reports] [--size S] [TABLE ...]`:
write reports/<table>.{md,tex,png} for every table (or the named ones) and print one line
per table with its filled and missing cells and unreadable records, so a gap is seen at
the terminal and not only inside the report.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from functools import cache
from typing import Any

from .collect import Expected, collect_table
from .render import write_report
from .spec import ReportSpecError, Row, TableSpec, load_specs


def composed_runs(spec: TableSpec, fingerprint: Callable[..., str | None], extra: list[str]) -> Expected:
    """Each trained row's run as `python -m deepsight.train` composes it from conf/ now
    (plus `extra`, e.g. the paths the sweep ran with), with the fingerprint of the clips its
    data config reads (`fingerprint(*clip_source(cfg.data))`; None when there are none here)."""
    import deepsight.schemas  # noqa: F401  (registers the training schemas)
    from deepsight.config import compose
    from deepsight.data.clips import clip_source

    def expected(row: Row, seed: int) -> tuple[dict[str, Any], str | None]:
        overrides = [*spec.run_overrides(row, seed), *extra]
        try:
            cfg = compose("train", overrides)
        except Exception as e:  # an ablation that does not exist, a bad train_overrides key
            raise ReportSpecError(f"{spec.path}: row {row.id}: cannot compose {' '.join(overrides)}: {e}") from e
        return cfg, fingerprint(*clip_source(cfg.data))

    return expected


def main(argv: list[str] | None = None) -> int:
    """Exit status 0 when every requested table was written, 2 for a bad spec or an unknown table."""
    parser = argparse.ArgumentParser(prog="python -m deepsight.reports", description=__doc__.split("\n\n")[0])
    parser.add_argument("--sweeps", default="sweeps", help="folder of <table>.yaml specs (default: sweeps)")
    parser.add_argument("--runs", default="runs", help="folder holding train/ and reference/ (default: runs)")
    parser.add_argument("--out", default="reports", help="where the reports go (default: reports)")
    parser.add_argument("--any-config", action="store_true",
                        help="count every finished record under a row's folder, whatever config trained it "
                             "(default: only the run the row composes to from conf/ now)")
    parser.add_argument("--override", action="append", default=[], metavar="KEY=VALUE",
                        help="added when composing each row's run, e.g. paths.data=/big/disk when the sweep ran "
                             "with its clips there (repeatable)")
    parser.add_argument("--size", default=None,
                        help="the size the sweeps ran at (size=smoke etc.; default: each file's own size, else "
                             "small): each row's run is composed with it")
    parser.add_argument("tables", nargs="*", metavar="TABLE", help="table names (default: every table)")
    args = parser.parse_args(argv)
    try:
        specs = load_specs(args.sweeps, args.size)
    except ReportSpecError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    names = [s.name for s in specs]
    unknown = [t for t in args.tables if t not in names]
    if unknown:
        print(f"error: unknown table(s) {', '.join(unknown)}; {args.sweeps} has: {', '.join(names) or 'none'}",
              file=sys.stderr)
        return 2
    from deepsight.data.clips import folder_fingerprint

    fingerprint = cache(folder_fingerprint)  # one scan per clip source, not per table
    written: dict[str, list] = {}
    for spec in specs:
        if args.tables and spec.name not in args.tables:
            continue
        try:
            result = collect_table(spec, args.runs, None if args.any_config else composed_runs(spec, fingerprint, args.override))
        except ReportSpecError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        files = write_report(result, args.out)
        written[spec.name] = files
        md = files[0]
        print(f"{md.with_suffix('')}.{{md,tex,png}}: {result.filled} cells filled, {result.missing} missing, "
              f"{len(result.unreadable)} unreadable records")
    if not specs:
        print(f"no table specs in {args.sweeps}", file=sys.stderr)
    if written:
        import time

        from deepsight.runinfo import git_state

        from .index import update_index

        command = "python -m deepsight.reports " + " ".join(argv if argv is not None else sys.argv[1:])
        print(update_index(args.out, written, command.strip(), git_state(), time.strftime("%Y-%m-%d")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
