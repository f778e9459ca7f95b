"""`python -m deepsight.reports [--sweeps sweeps] [--runs runs] [--out reports] [TABLE ...]`:
write reports/<table>.{md,tex,png} for every table (or the named ones) and print one line
per table with its filled and missing cells and unreadable records, so a gap is seen at
the terminal and not only inside the report.
"""

from __future__ import annotations

import argparse
import sys

from .collect import collect_table
from .render import write_report
from .spec import ReportSpecError, load_specs


def main(argv: list[str] | None = None) -> int:
    """Exit status 0 when every requested table was written, 2 for a bad spec or an unknown table."""
    parser = argparse.ArgumentParser(prog="python -m deepsight.reports", description=__doc__.split("\n\n")[0])
    parser.add_argument("--sweeps", default="sweeps", help="folder of <table>.yaml specs (default: sweeps)")
    parser.add_argument("--runs", default="runs", help="folder holding train/ and reference/ (default: runs)")
    parser.add_argument("--out", default="reports", help="where the reports go (default: reports)")
    parser.add_argument("tables", nargs="*", metavar="TABLE", help="table names (default: every table)")
    args = parser.parse_args(argv)
    try:
        specs = load_specs(args.sweeps)
    except ReportSpecError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    names = [s.name for s in specs]
    unknown = [t for t in args.tables if t not in names]
    if unknown:
        print(f"error: unknown table(s) {', '.join(unknown)}; {args.sweeps} has: {', '.join(names) or 'none'}",
              file=sys.stderr)
        return 2
    for spec in specs:
        if args.tables and spec.name not in args.tables:
            continue
        result = collect_table(spec, args.runs)
        md = write_report(result, args.out)[0]
        print(f"{md.with_suffix('')}.{{md,tex,png}}: {result.filled} cells filled, {result.missing} missing, "
              f"{len(result.unreadable)} unreadable records")
    if not specs:
        print(f"no table specs in {args.sweeps}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
