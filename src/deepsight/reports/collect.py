"""Run records -> table cells and claim verdicts. Every value in a cell comes from a
results.json; every record that is expected but absent, unreadable, unfinished, incompletely
evaluated or lacking the column's key is kept as a `Miss` with its reason, so a report can
say why a cell is empty or thinner than the spec asks for, instead of skipping silently.
"""

from __future__ import annotations

import json
import math
import statistics
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from deepsight.runinfo import config_diff

from .spec import Claim, Column, Row, TableSpec, source_text

# What a trained row's record must have been trained as: (config, clips fingerprint or None)
# for row and seed, as `python -m deepsight.train` composes it (`TableSpec.run_overrides`).
Expected = Callable[[Row, int], tuple[Mapping[str, Any], str | None]]

VERDICT_RULE = (
    "d = mean(better) - mean(worse), sign flipped where lower is better; "
    "se = sqrt(sd_b^2/n_b + sd_w^2/n_w), sd = 0 for a deterministic (det.) row or a benchmark's one run. "
    "holds if d > 2·se and d > 0; contradicted if d < -2·se; otherwise not resolved. "
    "A trained row with n < 2 gives \"not resolved: n < 2\" (two det. rows are compared as they are); "
    "a missing cell makes the claim not testable."
)


@dataclass(frozen=True)
class Unreadable:
    """A results.json that exists but cannot be parsed: reported and counted, never fatal."""

    path: Path
    error: str


@dataclass(frozen=True)
class Miss:
    """One expected value that is not in the table: `reason` is short (it goes into the
    cell), `detail` names the path. `column` is None when the whole record is missing."""

    row: str
    seed: int | None
    column: str | None
    reason: str
    detail: str


@dataclass(frozen=True)
class Cell:
    """The values of one column over one row's usable records."""

    row: str
    column: str
    values: tuple[float, ...]
    expected: int
    deterministic: bool
    excluded: tuple[tuple[str, int], ...] = ()  # (reason, how many records) not counted here
    measured: bool = False  # a benchmark row's one measurement (deterministic only in having no seeds)

    @property
    def n(self) -> int:
        return len(self.values)

    @property
    def filled(self) -> bool:
        return bool(self.values)

    @property
    def mean(self) -> float:
        return statistics.fmean(self.values)

    @property
    def sd(self) -> float | None:
        """Sample sd (ddof=1); 0 for a deterministic row; None for one trained run."""
        if self.deterministic:
            return 0.0
        return statistics.stdev(self.values) if self.n >= 2 else None

    @property
    def reason(self) -> str:
        """Why the cell is empty: one reason that covers every record stands alone
        ("not trained"), otherwise each reason with its count ("1 incomplete, 2 not trained")."""
        if len(self.excluded) == 1:
            reason, k = self.excluded[0]
            if k == self.expected and reason != "incomplete":
                return reason
        return ", ".join(f"{k} {reason}" for reason, k in self.excluded)


@dataclass(frozen=True)
class Verdict:
    claim: Claim
    status: str  # holds | contradicted | not resolved | not testable
    text: str  # the status with d, 2·se and the n's, or the reason


@dataclass
class TableResult:
    spec: TableSpec
    cells: dict[tuple[str, str], Cell]
    records: dict[str, int]  # row id -> usable records (n of the row)
    misses: list[Miss] = field(default_factory=list)
    unreadable: list[Unreadable] = field(default_factory=list)
    frame: pd.DataFrame = field(default_factory=pd.DataFrame)  # tidy: table,row,seed,column,value
    # row id -> {seed: the record's training curves} (train.training_curves), of the records counted
    curves: dict[str, dict[int, dict[str, list[list[float]]]]] = field(default_factory=dict)

    @property
    def n_records(self) -> int:
        return sum(self.records.values())

    @property
    def filled(self) -> int:
        return sum(c.filled for c in self.cells.values())

    @property
    def missing(self) -> int:
        return len(self.cells) - self.filled

    def cell(self, row: str, column: str) -> Cell:
        return self.cells[(row, column)]


def bench_record(runs: Path, spec: TableSpec) -> Path:
    """The one record of a table's benchmark rows (written by the sweep job)."""
    return Path(runs) / "bench" / spec.name / "results.json"


def record_paths(spec: TableSpec, row: Row, runs: Path) -> list[tuple[int | None, Path]]:
    """(seed, results.json) for each record the row should have; seed None for a reference."""
    if row.reference is not None:
        return [(None, runs / "reference" / row.reference / "results.json")]
    if row.bench is not None:
        return [(None, bench_record(runs, spec))]
    return [(s, runs / "train" / str(row.run) / f"seed{s}" / "results.json") for s in spec.seeds]


def _value(record: dict[str, Any], column: Column, path: Path, row: Row) -> tuple[float | None, str, str]:
    """(value, reason, detail): the value at `column.source` (`{bench}` = a bench row's
    name), or why there is none. A closed-loop value counts only when its block
    (closed_loop.<routes>) evaluated every route."""
    src = tuple(p.replace("{bench}", row.bench or "{bench}") for p in column.source)
    if src[0] == "closed_loop" and len(src) > 2:
        block = (record.get("closed_loop") or {}).get(src[1])
        if not isinstance(block, dict):
            return None, f"not evaluated on {src[1]}", f"{path} has no closed_loop.{src[1]}"
        done, expected = block.get("routes_evaluated"), block.get("routes_expected")
        if not isinstance(done, int) or not isinstance(expected, int) or done < expected:
            return None, "incomplete", f"{path}: closed_loop.{src[1]} evaluated {done} of {expected} routes"
    node: Any = record
    for part in src:
        if not isinstance(node, dict) or part not in node:
            return None, f"no {source_text(src)}", f"{path} has no key {part!r} (source {column.source_text})"
        node = node[part]
    if isinstance(node, bool) or not isinstance(node, int | float) or not math.isfinite(node):
        if node is None:  # the record says the figure does not apply (e.g. +CoT % of a row without CoT)
            return None, "n/a", f"{path}: {source_text(src)} is null (no such figure for this row)"
        return None, "not a number", f"{path}: {source_text(src)} = {node!r}"
    return float(node), "", ""


def _read(path: Path) -> tuple[dict[str, Any] | None, str]:
    try:
        record = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        return None, f"{type(e).__name__}: {e}"
    if not isinstance(record, dict):
        return None, f"not a JSON object but {type(record).__name__}"
    return record, ""


def other_config(record: dict[str, Any], config: Mapping[str, Any], data: str | None) -> list[str]:
    """How a run record differs from the run its row names (`runinfo.config_diff`; the
    clips only when both fingerprints are known): [] when it is that run."""
    diff = config_diff(record.get("config") or {}, config)
    old = record.get("data_fingerprint")
    if old is not None and data is not None and old != data:
        diff.append(f"clips: fingerprint {old} -> {data}")
    return diff


def collect_table(spec: TableSpec, runs: str | Path, expected: Expected | None = None) -> TableResult:
    """Read every record the spec names under `runs` and fill its cells. With `expected`,
    a trained row's record counts only if it is the run the row composes to: a record of
    another config (a hand-run override, an older default) is a miss naming the keys."""
    runs = Path(runs)
    result = TableResult(spec=spec, cells={}, records={})
    values: list[dict[str, Any]] = []
    for row in spec.rows:
        usable: list[tuple[int | None, Path, dict[str, Any]]] = []
        for seed, path in record_paths(spec, row, runs):
            if not path.is_file():
                result.misses.append(Miss(row.id, seed, None, row.needs or ("not trained" if row.run else "not run"),
                                          f"{path} does not exist"))
                continue
            record, error = _read(path)
            if record is None:
                result.unreadable.append(Unreadable(path, error))
                result.misses.append(Miss(row.id, seed, None, "unreadable", f"{path}: {error}"))
            elif record.get("status", "finished") != "finished":
                result.misses.append(Miss(row.id, seed, None, "unfinished",
                                          f"{path}: status {record.get('status')!r}"))
            elif expected is not None and seed is not None and (diff := other_config(record, *expected(row, seed))):
                shown = "; ".join(diff[:4]) + (f"; and {len(diff) - 4} more" if len(diff) > 4 else "")
                result.misses.append(Miss(row.id, seed, None, "other config",
                                          f"{path} is not {' '.join(spec.run_overrides(row, seed))}: {shown}"))
            else:
                usable.append((seed, path, record))
        result.records[row.id] = len(usable)
        found = {seed: rec["curves"] for seed, _, rec in usable
                 if seed is not None and rec.get("curves") and "error" not in rec["curves"]}
        if found:
            result.curves[row.id] = found
        for column in spec.columns:
            for seed, path, record in usable:
                value, reason, detail = _value(record, column, path, row)
                if value is None:
                    result.misses.append(Miss(row.id, seed, column.key, reason, detail))
                else:
                    values.append({"table": spec.name, "row": row.id, "seed": seed, "column": column.key,
                                   "value": value})
    result.frame = pd.DataFrame(values, columns=["table", "row", "seed", "column", "value"])
    for row in spec.rows:
        for column in spec.columns:
            vals = result.frame.loc[(result.frame.row == row.id) & (result.frame.column == column.key), "value"]
            why = Counter(m.reason for m in result.misses
                          if m.row == row.id and m.column in (None, column.key))
            result.cells[(row.id, column.key)] = Cell(
                row=row.id, column=column.key, values=tuple(vals.tolist()),
                expected=1 if row.deterministic else len(spec.seeds), deterministic=row.deterministic,
                measured=row.bench is not None,
                excluded=tuple(why.items()))
    return result


def judge(claim: Claim, result: TableResult) -> Verdict:
    """The verdict of one claim on the measured cells (rule: VERDICT_RULE)."""
    column = result.spec.column(claim.column)
    b, w = result.cell(claim.better, claim.column), result.cell(claim.worse, claim.column)
    for cell in (b, w):
        if not cell.filled:
            return Verdict(claim, "not testable", f"not testable: row {cell.row} {column.label} is missing "
                                                  f"({cell.reason})")
    f = column.digits + 1
    sign = 1.0 if column.higher_better else -1.0
    d = sign * (b.mean - w.mean)
    ns = f"n = {_n(b)} vs {_n(w)}"
    if any(c.sd is None for c in (b, w)):
        return Verdict(claim, "not resolved", f"not resolved: n < 2 (d = {d:.{f}f}; {ns})")
    se = math.sqrt(b.sd**2 / b.n + w.sd**2 / w.n)
    stats = f"d = {d:.{f}f}, 2·se = {2 * se:.{f}f}; {ns}"
    if d > 2 * se and d > 0:
        return Verdict(claim, "holds", f"holds ({stats})")
    if d < -2 * se:
        return Verdict(claim, "contradicted", f"contradicted ({stats})")
    return Verdict(claim, "not resolved", f"not resolved ({stats})")


def _n(cell: Cell) -> str:
    return ("1 run" if cell.measured else "det.") if cell.deterministic else str(cell.n)
