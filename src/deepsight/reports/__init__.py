"""`make reports`: the paper's tables regenerated from run records. Table specs come from
the `table:` node of sweeps/*.yaml (spec), values from runs/**/results.json (collect), and
each table becomes reports/<name>.md, .tex and .png (render). Every number in a report is
either read from a record or the paper's own, labelled "paper"; a missing cell says why.
"""

from .collect import (
    VERDICT_RULE,
    Cell,
    Miss,
    TableResult,
    Unreadable,
    Verdict,
    collect_table,
    judge,
)
from .render import render_latex, render_markdown, render_png, write_report
from .spec import Claim, Column, Describe, ReportSpecError, Row, TableSpec, load_spec, load_specs

__all__ = [
    "VERDICT_RULE", "Cell", "Claim", "Column", "Describe", "Miss", "ReportSpecError", "Row", "TableResult",
    "TableSpec", "Unreadable", "Verdict", "collect_table", "judge", "load_spec", "load_specs",
    "render_latex", "render_markdown", "render_png", "write_report",
]
