"""Table specs: the `table:` node of each sweeps/<name>.yaml, checked and turned into
dataclasses. A wrong spec fails here, naming the file and the key, rather than producing a
report with a silently wrong or empty cell.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf


class ReportSpecError(ValueError):
    """A table spec that cannot be reported on: the message names the file and the key."""


@dataclass(frozen=True)
class Describe:
    """A descriptive column: its values come from each row (e.g. `type: VAE`)."""

    key: str
    label: str


@dataclass(frozen=True)
class Column:
    """A measured column: `source` is the path of its value inside a results.json."""

    key: str
    label: str
    source: tuple[str, ...]
    higher_better: bool
    digits: int = 2

    @property
    def source_text(self) -> str:
        """The source as the spec wrote it: dotted, or as a list when a key holds a dot."""
        return source_text(self.source)


def source_text(parts: tuple[str, ...]) -> str:
    if any("." in p for p in parts):
        return "[" + ", ".join(parts) + "]"
    return ".".join(parts)


@dataclass(frozen=True)
class Row:
    """One table row: a trained run (`run`, one record per seed), a deterministic
    reference agent (`reference`, one record), or a row of a benchmark (`bench`: the name
    of a row in the one record `runs/bench/<table>/results.json`; a column's source reads
    it through `{bench}`). `needs`: what its runs need that a machine may lack (e.g. the
    nuScenes data), the reason its cells give while it has no record."""

    id: str
    describe: dict[str, str]
    run: str | None = None
    reference: str | None = None
    bench: str | None = None
    paper: dict[str, float] = field(default_factory=dict)
    needs: str | None = None

    @property
    def kind(self) -> str:
        return "run" if self.run is not None else "reference" if self.reference is not None else "bench"

    @property
    def deterministic(self) -> bool:
        """One record, no seeds: a reference agent's drive or a benchmark's measurement."""
        return self.run is None


@dataclass(frozen=True)
class Claim:
    """A statement of the paper: row `better` beats row `worse` on `column`."""

    text: str
    column: str
    better: str
    worse: str


@dataclass(frozen=True)
class FigureSpec:
    """What the table's PNG shows: `bars` (one column per row, the default), `grouped`
    (every column per row: e.g. the abilities), or `curve` (one column against a numeric
    `describe` key: e.g. DS against lambda_world)."""

    kind: str = "bars"
    column: str | None = None  # bars / curve: the column (default: the first higher-better one)
    x: str | None = None  # curve: the describe key read as a number


FIGURES = ("bars", "grouped", "curve")


@dataclass(frozen=True)
class TableSpec:
    name: str
    path: Path
    paper_label: str
    caption: str
    seeds: tuple[int, ...]
    describe: tuple[Describe, ...]
    columns: tuple[Column, ...]
    rows: tuple[Row, ...]
    claims: tuple[Claim, ...] = ()
    notes: str = ""
    train_overrides: tuple[str, ...] = ()  # the sweep file's, added to every row's training
    size: str = "small"  # every row's training size (conf/size/), handed on as size=<size>
    bench_args: tuple[str, ...] = ()  # the sweep file's arguments of its benchmark (bench rows)
    figure: FigureSpec = FigureSpec()

    def run_overrides(self, row: Row, seed: int) -> list[str]:
        """What `python -m deepsight.train` composes a trained row's run from: the sweep
        job trains it so, and the reports compare each record's config with it."""
        if row.run is None:
            raise ReportSpecError(f"{self.path}: row {row.id} is a reference agent, not a trained run")
        return [f"+ablation={row.run}", f"seed={seed}", f"size={self.size}", *self.train_overrides]

    def column(self, key: str) -> Column:
        return next(c for c in self.columns if c.key == key)

    def row(self, row_id: str) -> Row:
        return next(r for r in self.rows if r.id == row_id)


def _need(node: dict[str, Any], key: str, where: str, path: Path) -> Any:
    if not isinstance(node, dict) or key not in node or node[key] is None:
        raise ReportSpecError(f"{path}: missing key {where}.{key}")
    return node[key]


def _known(node: dict[str, Any], allowed: set[str], where: str, path: Path) -> None:
    """An unknown key is a typo or a YAML slip (`{a: x, y}` in a flow mapping makes `y` a
    key and cuts `a` short): either would change the table without a word."""
    if not isinstance(node, dict):
        raise ReportSpecError(f"{path}: {where} must be a mapping, got {node!r}")
    unknown = sorted(str(k) for k in node if k not in allowed)
    if unknown:
        known = ", ".join(sorted(allowed))
        raise ReportSpecError(f"{path}: unknown key {where}.{unknown[0]!r} (known: {known}; "
                              "a value holding a comma needs quotes in a {...} mapping)")


def _list(node: dict[str, Any], key: str, where: str, path: Path, required: bool = True) -> list[Any]:
    value = _need(node, key, where, path) if required else node.get(key) or []
    if not isinstance(value, list):
        raise ReportSpecError(f"{path}: {where}.{key} must be a list, got {type(value).__name__}")
    return value


def _source(value: Any, where: str, path: Path) -> tuple[str, ...]:
    """'a.b.c' splits on '.' (parts may hold '/', e.g. `metrics.val/l2_1s`); a list of parts
    allows a key that itself contains a dot (`[metrics, "val/l2_0.5s"]`)."""
    parts = value.split(".") if isinstance(value, str) else value
    if not isinstance(parts, list | tuple) or not parts or not all(isinstance(p, str) and p for p in parts):
        raise ReportSpecError(f"{path}: {where}.source must be a dotted string or a list of keys, "
                              f"got {value!r}")
    return tuple(parts)


def _describe(node: Any, where: str, path: Path) -> Describe:
    _known(node, {"key", "label"}, where, path)
    return Describe(str(_need(node, "key", where, path)), str(_need(node, "label", where, path)))


def _column(node: Any, where: str, path: Path) -> Column:
    _known(node, {"key", "label", "source", "digits", "higher_better"}, where, path)
    higher = _need(node, "higher_better", where, path)
    if not isinstance(higher, bool):
        raise ReportSpecError(f"{path}: {where}.higher_better must be true or false, got {higher!r}")
    digits = node.get("digits", 2)
    if not isinstance(digits, int) or isinstance(digits, bool) or digits < 0:
        raise ReportSpecError(f"{path}: {where}.digits must be a non-negative integer, got {digits!r}")
    return Column(key=str(_need(node, "key", where, path)), label=str(_need(node, "label", where, path)),
                  source=_source(_need(node, "source", where, path), where, path),
                  higher_better=higher, digits=digits)


def _row(node: Any, where: str, path: Path, describe: tuple[Describe, ...], columns: set[str]) -> Row:
    row_id = str(_need(node, "id", where, path))
    _known(node, {"id", "run", "reference", "bench", "paper", "needs", *(d.key for d in describe)}, where, path)
    run, reference, bench = node.get("run"), node.get("reference"), node.get("bench")
    if sum(v is not None for v in (run, reference, bench)) != 1:
        raise ReportSpecError(f"{path}: {where} (id {row_id}) needs exactly one of run/reference/bench")
    paper = node.get("paper") or {}
    if not isinstance(paper, dict):
        raise ReportSpecError(f"{path}: {where}.paper must be a mapping of column key to number")
    for key, value in paper.items():
        if key not in columns:
            known = ", ".join(sorted(columns))
            raise ReportSpecError(f"{path}: {where}.paper.{key} is not a column key ({known})")
        if not isinstance(value, int | float) or isinstance(value, bool):
            raise ReportSpecError(f"{path}: {where}.paper.{key} must be a number, got {value!r}")
    return Row(id=row_id, describe={d.key: str(_need(node, d.key, where, path)) for d in describe},
               run=None if run is None else str(run), reference=None if reference is None else str(reference),
               bench=None if bench is None else str(bench), paper={k: float(v) for k, v in paper.items()},
               needs=None if node.get("needs") is None else str(node["needs"]))


def _claim(node: Any, where: str, path: Path, rows: set[str], columns: set[str]) -> Claim:
    _known(node, {"text", "column", "better", "worse"}, where, path)
    claim = Claim(text=str(_need(node, "text", where, path)), column=str(_need(node, "column", where, path)),
                  better=str(_need(node, "better", where, path)), worse=str(_need(node, "worse", where, path)))
    if claim.column not in columns:
        raise ReportSpecError(f"{path}: {where}.column {claim.column!r} is not a column key")
    for key in ("better", "worse"):
        if getattr(claim, key) not in rows:
            raise ReportSpecError(f"{path}: {where}.{key} {getattr(claim, key)!r} is not a row id")
    return claim


def _unique(keys: list[str], what: str, path: Path) -> None:
    seen = set()
    for key in keys:
        if key in seen:
            raise ReportSpecError(f"{path}: duplicate {what} {key!r}")
        seen.add(key)


def load_spec(path: str | Path, size: str | None = None) -> TableSpec:
    """The checked `table:` node of one sweep file (its `hydra:` and `defaults:` are not ours);
    its rows train at the size its defaults list picks, else at `size` (the sweep's size=,
    default small)."""
    path = Path(path)
    try:
        cfg = OmegaConf.load(path)
        node = {k: OmegaConf.to_container(cfg[k], resolve=True) if OmegaConf.is_config(cfg[k]) else cfg[k]
                for k in ("table", "train_overrides", "size") if k in cfg}  # bench_args: the sweep job's
    except Exception as e:  # YAML syntax, a broken interpolation: a spec error of this file
        raise ReportSpecError(f"{path}: cannot read table: {e}") from e
    own = _defaults_size(cfg)
    if own is not None:
        node["size"] = own
    elif size is not None and "size" not in node:
        node["size"] = size
    return parse_spec(node, path)


def _defaults_size(cfg: Any) -> str | None:
    """The size a sweep file picks in its defaults list (`- override size: demo`), if any."""
    for entry in cfg.get("defaults") or []:
        if OmegaConf.is_dict(entry):
            for key, value in entry.items():
                if str(key).replace("override", "").strip(" /") == "size":
                    return str(value)
    return None


def parse_spec(sweep: Any, path: Path) -> TableSpec:
    """The TableSpec of a sweep file's contents (`table:` and `train_overrides:`), read from
    disk by `load_spec` or composed by the sweep job (its overrides included)."""
    node = sweep.get("table") if isinstance(sweep, dict) else None
    if not isinstance(node, dict):
        raise ReportSpecError(f"{path}: missing key table (a mapping)")
    overrides = sweep.get("train_overrides") or []
    bench_args = sweep.get("bench_args") or []
    size = sweep.get("size") or "small"
    if not isinstance(size, str):
        raise ReportSpecError(f"{path}: size must be the name of a conf/size/ file, got {size!r}")
    if not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides):
        raise ReportSpecError(f"{path}: train_overrides must be a list of key=value strings, got {overrides!r}")
    if not isinstance(bench_args, list) or not all(isinstance(o, str) for o in bench_args):
        raise ReportSpecError(f"{path}: bench_args must be a list of strings, got {bench_args!r}")
    _known(node, {"name", "paper_label", "caption", "seeds", "describe", "columns", "rows", "claims", "notes",
                  "figure"}, "table", path)
    name = str(_need(node, "name", "table", path))
    if name != path.stem:
        raise ReportSpecError(f"{path}: table.name {name!r} must equal the file stem {path.stem!r}")
    seeds = _list(node, "seeds", "table", path)
    if not seeds or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise ReportSpecError(f"{path}: table.seeds must be a non-empty list of integers, got {seeds!r}")
    _unique([str(s) for s in seeds], "seed", path)
    describe = tuple(_describe(d, f"table.describe[{i}]", path)
                     for i, d in enumerate(_list(node, "describe", "table", path, required=False)))
    columns = tuple(_column(c, f"table.columns[{i}]", path)
                    for i, c in enumerate(_list(node, "columns", "table", path)))
    if not columns:
        raise ReportSpecError(f"{path}: table.columns is empty")
    _unique([c.key for c in columns], "column key", path)
    keys = {c.key for c in columns}
    rows = tuple(_row(r, f"table.rows[{i}]", path, describe, keys)
                 for i, r in enumerate(_list(node, "rows", "table", path)))
    _unique([r.id for r in rows], "row id", path)
    ids = {r.id for r in rows}
    claims = tuple(_claim(c, f"table.claims[{i}]", path, ids, keys)
                   for i, c in enumerate(_list(node, "claims", "table", path, required=False)))
    return TableSpec(name=name, path=path, paper_label=str(_need(node, "paper_label", "table", path)),
                     caption=str(_need(node, "caption", "table", path)), seeds=tuple(seeds), describe=describe,
                     columns=columns, rows=rows, claims=claims, notes=str(node.get("notes") or "").strip(),
                     train_overrides=tuple(overrides), bench_args=tuple(bench_args), size=size,
                     figure=_figure(node.get("figure"), path, keys, describe, rows))


def _figure(node: Any, path: Path, columns: set[str], describe: tuple[Describe, ...],
            rows: tuple[Row, ...]) -> FigureSpec:
    if node is None:
        return FigureSpec()
    if not isinstance(node, dict):
        raise ReportSpecError(f"{path}: table.figure must be a mapping, got {node!r}")
    _known(node, {"kind", "column", "x"}, "table.figure", path)
    fig = FigureSpec(kind=str(node.get("kind", "bars")), column=node.get("column"), x=node.get("x"))
    if fig.kind not in FIGURES:
        raise ReportSpecError(f"{path}: table.figure.kind {fig.kind!r} is not one of {', '.join(FIGURES)}")
    if fig.column is not None and fig.column not in columns:
        raise ReportSpecError(f"{path}: table.figure.column {fig.column!r} is not a column ({sorted(columns)})")
    if fig.kind == "curve":
        if fig.x not in {d.key for d in describe}:
            raise ReportSpecError(f"{path}: table.figure.x {fig.x!r} must be a describe key "
                                  f"({[d.key for d in describe]})")
        for r in rows:
            try:
                float(r.describe[fig.x])
            except (KeyError, ValueError) as e:
                raise ReportSpecError(f"{path}: row {r.id}: {fig.x} = {r.describe.get(fig.x)!r} is not a number "
                                      f"(table.figure.x)") from e
    return fig


def load_specs(sweeps_dir: str | Path, size: str | None = None) -> list[TableSpec]:
    """Every sweeps/*.yaml, sorted by name. Each must hold a `table:` node: a sweep file
    that is no table would otherwise vanish from `make reports` without a word."""
    return [load_spec(p, size) for p in sorted(Path(sweeps_dir).glob("*.yaml"))]
