"""`make reports`: table specs from sweeps/*.yaml, cells from results.json records, and the
.md/.tex/.png written from them. Each test builds its own spec and records in tmp_path; the
expected numbers are computed here with numpy, not copied from the code under test."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from deepsight.reports import (
    Claim,
    ReportSpecError,
    collect_table,
    judge,
    load_spec,
    load_specs,
    render_latex,
    render_markdown,
    write_report,
)
from deepsight.reports.__main__ import main

ROOT = Path(__file__).resolve().parents[1]

SPEC = {
    "defaults": ["_self_"],  # a sweep file's other nodes are not the report's business
    "hydra": {"sweep": {"dir": "runs/train/${name}"}},
    "table": {
        "name": "mini",
        "paper_label": "tab:mini",
        "caption": "A mini table with 100% of the_special & chars.",
        "seeds": [0, 1, 2],
        "describe": [{"key": "type", "label": "Type"}],
        "columns": [
            {"key": "DS", "label": "DS", "source": "closed_loop.dev10.driving_score", "digits": 2,
             "higher_better": True},
            {"key": "L2", "label": "L2 (m)", "source": ["metrics", "val/l2_0.5s"], "digits": 3,
             "higher_better": False},
        ],
        "rows": [
            {"id": "a", "type": "DINOv3", "run": "run_a", "paper": {"DS": 74.79, "L2": 0.3}},
            {"id": "b", "type": "VAE", "run": "run_b", "paper": {"DS": 27.75}},
            {"id": "ref", "type": "Expert", "reference": "expert", "paper": {}},
        ],
        "claims": [
            {"text": "a drives better than b", "column": "DS", "better": "a", "worse": "b"},
            {"text": "b predicts better than a", "column": "L2", "better": "b", "worse": "a"},
        ],
        "notes": "Seeds 0-2; the paper does not say how many.\n",
    },
}


def write_spec(folder: Path, spec: dict | None = None, name: str = "mini") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(spec or SPEC, sort_keys=False))
    return path


def write_record(runs: Path, run: str, seed: int | None, ds: float | None = None, l2: float | None = None,
                 evaluated: int = 10) -> Path:
    """A results.json like training + the sweep job write it (reference agent when seed is None)."""
    record: dict = {"name": run, "status": "finished", "config_hash": "ab12cd34ef56"}
    if seed is None:
        record = {"name": run, "reference": True}
        path = runs / "reference" / run / "results.json"
    else:
        record["seed"] = seed
        path = runs / "train" / run / f"seed{seed}" / "results.json"
    if l2 is not None:
        record["metrics"] = {"val/l2_0.5s": l2, "val/l2_1s": 2 * l2}
    if ds is not None:
        record["closed_loop"] = {"dev10": {"driving_score": ds, "route_completion": 60.0,
                                           "routes_evaluated": evaluated, "routes_expected": 10}}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record))
    return path


A_DS, A_L2 = [40.0, 44.0, 48.5], [0.30, 0.32, 0.35]
B_DS, B_L2 = [30.0, 31.0], [0.40, 0.41]


@pytest.fixture
def full(tmp_path):
    """Row a: three seeds; row b: seeds 0 and 1 only; the expert: one record, no metrics."""
    sweeps, runs = tmp_path / "sweeps", tmp_path / "runs"
    write_spec(sweeps)
    for seed, (ds, l2) in enumerate(zip(A_DS, A_L2, strict=True)):
        write_record(runs, "run_a", seed, ds, l2)
    for seed, (ds, l2) in enumerate(zip(B_DS, B_L2, strict=True)):
        write_record(runs, "run_b", seed, ds, l2)
    write_record(runs, "expert", None, ds=88.0)
    return sweeps, runs


def table_line(md: str, row_id: str) -> str:
    """The measured table's line of a row (the first table; the paper block comes after)."""
    return next(line for line in md.splitlines() if line.startswith(f"| {row_id} |"))


def test_cells_are_mean_sd_and_n_of_the_records(full):
    sweeps, runs = full
    result = collect_table(load_specs(sweeps)[0], runs)
    md = render_markdown(result)
    a = table_line(md, "a")
    m, s = np.mean(A_DS), np.std(A_DS, ddof=1)
    assert f"**{m:.2f}** ± {s:.2f} (n=3)" in a  # best DS among trained rows: bold
    m, s = np.mean(A_L2), np.std(A_L2, ddof=1)
    assert f"**{m:.3f}** ± {s:.3f} (n=3)" in a  # lower is better: a has the best L2
    assert a.endswith("| 3 |")
    assert result.cell("a", "DS").values == tuple(A_DS)
    assert set(result.frame.columns) == {"table", "row", "seed", "column", "value"}
    assert len(result.frame) == 3 * 2 + 2 * 2 + 1
    ref = table_line(md, "ref")
    assert "88.00 (det.)" in ref and "— no [metrics, val/l2_0.5s]" in ref and ref.endswith("| det. |")
    assert "**88.00**" not in md  # a reference agent is a yardstick, never bolded
    # the paper block: the paper's own numbers, labelled, after the measured table
    paper = md.split("## Paper")[1].split("## Claims")[0]
    assert "74.79" in paper and "0.300" in paper and "27.75" in paper and "74.79" not in md.split("## Paper")[0]
    assert "generated by python -m deepsight.reports from 6 records" in md
    assert md.rstrip().endswith("Seeds 0-2; the paper does not say how many.")


def test_partial_seeds_say_n_of_and_list_the_missing_seed(full):
    sweeps, runs = full
    md = render_markdown(collect_table(load_specs(sweeps)[0], runs))
    b = table_line(md, "b")
    assert f"{np.mean(B_DS):.2f} ± {np.std(B_DS, ddof=1):.2f} (n=2 of 3; 1 not trained)" in b
    assert b.endswith("| 2 of 3 |")
    missing = md.split("## Missing records and cells")[1]
    seed2 = runs / "train" / "run_b" / "seed2" / "results.json"
    assert f"- row b (`run_b`), seed 2, all columns: not trained — {seed2} does not exist" in missing
    assert "seed 0" not in missing and "seed 1" not in missing


def test_claim_verdicts_hold_and_contradict(full):
    sweeps, runs = full
    result = collect_table(load_specs(sweeps)[0], runs)
    holds, contra = (judge(c, result) for c in result.spec.claims)
    d = np.mean(A_DS) - np.mean(B_DS)
    se = np.sqrt(np.var(A_DS, ddof=1) / 3 + np.var(B_DS, ddof=1) / 2)
    assert holds.status == "holds" and d > 2 * se
    assert holds.text == f"holds (d = {d:.3f}, 2·se = {2 * se:.3f}; n = 3 vs 2)"
    d = -(np.mean(B_L2) - np.mean(A_L2))  # lower is better: b's higher L2 counts against it
    se = np.sqrt(np.var(B_L2, ddof=1) / 2 + np.var(A_L2, ddof=1) / 3)
    assert contra.status == "contradicted" and d < -2 * se
    assert contra.text == f"contradicted (d = {d:.4f}, 2·se = {2 * se:.4f}; n = 2 vs 3)"
    md = render_markdown(result)
    assert "Verdict rule:" in md and md.count("Verdict rule:") == 1
    assert "- a drives better than b (DS: row a over row b): **holds** (d = " in md
    assert "- b predicts better than a (L2 (m): row b over row a): **contradicted** (d = " in md
    # a trained row against the deterministic expert: se uses sd = 0 for the expert
    v = judge(Claim("expert beats a", "DS", "ref", "a"), result)
    d, se = 88.0 - np.mean(A_DS), np.std(A_DS, ddof=1) / np.sqrt(3)
    assert v.status == "holds" and v.text == f"holds (d = {d:.3f}, 2·se = {2 * se:.3f}; n = det. vs 3)"
    assert judge(Claim("no L2 for the expert", "L2", "a", "ref"), result).status == "not testable"


def test_claims_not_resolved_or_not_testable(tmp_path):
    sweeps, runs = tmp_path / "sweeps", tmp_path / "runs"
    spec = load_spec(write_spec(sweeps))
    for seed, ds in enumerate([40.0, 50.0, 60.0]):
        write_record(runs, "run_a", seed, ds, 0.3)
    for seed, ds in enumerate([45.0, 46.0, 47.0]):
        write_record(runs, "run_b", seed, ds, 0.3)
    v = judge(spec.claims[0], collect_table(spec, runs))
    d, se = 50.0 - 46.0, np.sqrt(np.var([40, 50, 60], ddof=1) / 3 + np.var([45, 46, 47], ddof=1) / 3)
    assert v.status == "not resolved" and d < 2 * se
    assert v.text == f"not resolved (d = {d:.3f}, 2·se = {2 * se:.3f}; n = 3 vs 3)"
    # one seed of b: no spread to compare with
    runs1 = tmp_path / "runs1"
    for seed in range(3):
        write_record(runs1, "run_a", seed, 40.0 + seed, 0.3)
    write_record(runs1, "run_b", 0, 10.0, 0.3)
    v = judge(spec.claims[0], collect_table(spec, runs1))
    assert v.status == "not resolved" and v.text.startswith("not resolved: n < 2") and "n = 3 vs 1" in v.text
    # b never trained: not testable, with the reason
    runs2 = tmp_path / "runs2"
    write_record(runs2, "run_a", 0, 40.0, 0.3)
    v = judge(spec.claims[0], collect_table(spec, runs2))
    assert v.status == "not testable" and v.text == "not testable: row b DS is missing (not trained)"


def test_gaps_are_explained_and_a_corrupt_record_is_not_fatal(tmp_path, capsys):
    """Row a: seed 0 fine, seed 1 corrupt, seed 2 evaluated on 7 of 10 routes; row b never
    trained; the expert ran, but not on dev10."""
    sweeps, runs, out = tmp_path / "sweeps", tmp_path / "runs", tmp_path / "reports"
    write_spec(sweeps)
    write_record(runs, "run_a", 0, 40.0, 0.3)
    corrupt = write_record(runs, "run_a", 1, 99.0, 0.1)
    corrupt.write_text('{"name": "run_a", "metrics": {')
    incomplete = write_record(runs, "run_a", 2, 10.0, 0.2, evaluated=7)
    expert = write_record(runs, "expert", None)
    expert.write_text(json.dumps({"name": "expert", "reference": True, "closed_loop": {"longest6": {}}}))

    assert main(["--sweeps", str(sweeps), "--runs", str(runs), "--out", str(out), "--any-config"]) == 0
    printed = capsys.readouterr().out.strip().splitlines()
    assert printed == [f"{out / 'mini'}.{{md,tex,png}}: 2 cells filled, 4 missing, 1 unreadable records",
                       str(out / "README.md")]  # its file list, updated
    md = (out / "mini.md").read_text()
    a = table_line(md, "a")
    assert "**40.00** (n=1 of 3; 1 unreadable, 1 incomplete)" in a  # the 7-route evaluation does not count
    assert f"**{np.mean([0.3, 0.2]):.3f}** ± {np.std([0.3, 0.2], ddof=1):.3f} (n=2 of 3; 1 unreadable)" in a
    assert "99.00" not in md and "10.00" not in md  # neither the corrupt nor the incomplete value
    assert a.endswith("| 2 of 3 |")
    assert table_line(md, "b").count("— not trained") == 2
    ref = table_line(md, "ref")
    assert "— not evaluated on dev10" in ref and "— no [metrics, val/l2_0.5s]" in ref
    never = runs / "train" / "run_b" / "seed0" / "results.json"
    assert f"- row b (`run_b`), seed 0, all columns: not trained — {never} does not exist" in md
    assert f"DS: incomplete — {incomplete}: closed_loop.dev10 evaluated 7 of 10 routes" in md
    assert f"DS: not evaluated on dev10 — {expert} has no closed_loop.dev10" in md
    assert f"L2 (m): no [metrics, val/l2_0.5s] — {expert} has no key 'metrics'" in md
    unreadable = md.split("## Unreadable records (1)")[1].split("##")[0]
    assert f"- `{corrupt}`: JSONDecodeError:" in unreadable
    assert "row a over row b): **not testable**: row b DS is missing (not trained)" in md
    assert "(n=1 of 3; 1 unreadable, 1 incomplete)" in md
    tex = (out / "mini.tex").read_text()
    assert tex.count("--") >= 4  # missing cells
    assert (out / "mini.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_latex_is_a_booktabs_table_with_pm_and_escaped_labels(full):
    sweeps, runs = full
    tex = render_latex(collect_table(load_specs(sweeps)[0], runs))
    for rule in (r"\toprule", r"\midrule", r"\bottomrule", r"\begin{tabular}{llcc", r"\end{table}"):
        assert rule in tex
    assert r"\label{tab:mini-ours}" in tex and r"\documentclass" not in tex
    assert r"100\% of the\_special \& chars." in tex
    assert r"DS $\uparrow$ & L2 (m) $\downarrow$" in tex
    m, s = np.mean(A_DS), np.std(A_DS, ddof=1)
    assert rf"\textbf{{{m:.2f}}}{{\scriptsize$\pm${s:.2f}}}" in tex
    m, s = np.mean(B_DS), np.std(B_DS, ddof=1)
    assert rf"b & VAE & {m:.2f}{{\scriptsize$\pm${s:.2f}}}" in tex
    assert r"ref & Expert & 88.00 & -- & det. \\" in tex


def test_reports_are_deterministic(full, tmp_path):
    sweeps, runs = full
    one, two = tmp_path / "one", tmp_path / "two"
    write_report(collect_table(load_specs(sweeps)[0], runs), one)
    assert main(["--sweeps", str(sweeps), "--runs", str(runs), "--out", str(two), "--any-config", "mini"]) == 0
    for ext in (".md", ".tex"):
        assert (one / f"mini{ext}").read_bytes() == (two / f"mini{ext}").read_bytes()
    assert (two / "mini.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in two.iterdir()) == ["README.md", "mini.md", "mini.png", "mini.tex"]  # no temp files


def test_cli_runs_as_a_module_and_rejects_an_unknown_table(full, tmp_path, capsys):
    sweeps, runs = full
    out = tmp_path / "out"
    assert main(["--sweeps", str(sweeps), "--runs", str(runs), "--out", str(out), "--any-config"]) == 0
    line = f"{out / 'mini'}.{{md,tex,png}}: 5 cells filled, 1 missing, 0 unreadable records\n{out / 'README.md'}\n"
    assert capsys.readouterr().out == line
    # without --any-config each row is composed from conf/: run_a is no ablation there
    assert main(["--sweeps", str(sweeps), "--runs", str(runs), "--out", str(out)]) == 2
    assert "row a: cannot compose +ablation=run_a seed=0" in capsys.readouterr().err
    assert main(["--sweeps", str(sweeps), "--runs", str(runs), "--out", str(out), "nope"]) == 2
    assert "unknown table(s) nope" in capsys.readouterr().err


def test_a_record_of_another_config_is_a_miss_naming_the_keys(full):
    """A hand-run override or an older default under a row's folder is not that row."""
    sweeps, runs = full
    for seed in (0, 1, 2):
        rec_path = runs / "train" / "run_a" / f"seed{seed}" / "results.json"
        rec = json.loads(rec_path.read_text())
        rec["config"] = {"optim": {"lr": 1e-3 if seed == 2 else 1e-4}, "seed": seed}
        rec["data_fingerprint"] = "0123456789ab"
        rec_path.write_text(json.dumps(rec))
    spec = load_specs(sweeps)[0]
    asked: list[tuple[str, int]] = []

    def expected(row, seed):
        asked.append((row.id, seed))
        return {"optim": {"lr": 1e-4}, "seed": seed}, "0123456789ab"

    result = collect_table(spec, runs, expected)
    cell = result.cell("a", "DS")
    assert cell.values == tuple(A_DS[:2]) and dict(cell.excluded) == {"other config": 1}
    miss = next(m for m in result.misses if m.reason == "other config")
    assert miss.seed == 2 and "optim.lr: 0.001 -> 0.0001" in miss.detail
    assert "+ablation=run_a seed=2" in miss.detail
    assert ("ref", 0) not in asked  # reference agents have no training config
    # other clips make another run too; a fingerprint unknown on this machine is not held against it
    assert collect_table(spec, runs, lambda r, s: ({"optim": {"lr": 1e-4}, "seed": s}, "ffffffffffff")) \
        .cell("a", "DS").values == ()
    assert collect_table(spec, runs, lambda r, s: ({"optim": {"lr": 1e-4}, "seed": s}, None)) \
        .cell("a", "DS").n == 2


def _bad(tmp_path: Path, change, name: str = "mini") -> str:
    spec = copy.deepcopy(SPEC)
    change(spec["table"])
    path = write_spec(tmp_path / "bad", spec, name)
    with pytest.raises(ReportSpecError) as e:
        load_spec(path)
    assert str(path) in str(e.value)
    return str(e.value)


def test_spec_errors_name_the_file_and_the_key(tmp_path):
    def dup(t):
        t["rows"][1]["id"] = "a"

    assert "duplicate row id 'a'" in _bad(tmp_path, dup)
    assert "table.claims[0].better 'zz' is not a row id" in _bad(
        tmp_path, lambda t: t["claims"][0].update(better="zz"))
    assert "table.claims[1].column 'RC' is not a column key" in _bad(
        tmp_path, lambda t: t["claims"][1].update(column="RC"))
    assert "table.rows[1].paper.RC is not a column key" in _bad(
        tmp_path, lambda t: t["rows"][1]["paper"].update(RC=1.0))
    assert "table.rows[2] (id ref) needs exactly one of run/reference" in _bad(
        tmp_path, lambda t: t["rows"][2].update(run="x"))
    assert "table.rows[0] (id a) needs exactly one of run/reference" in _bad(
        tmp_path, lambda t: t["rows"][0].pop("run"))
    assert "missing key table.columns[0].source" in _bad(tmp_path, lambda t: t["columns"][0].pop("source"))
    assert "missing key table.caption" in _bad(tmp_path, lambda t: t.pop("caption"))
    assert "missing key table.rows[1].type" in _bad(tmp_path, lambda t: t["rows"][1].pop("type"))
    assert "unknown key table.rows[1].'no CoT)'" in _bad(  # {type: VAE (x, no CoT)} in a flow mapping
        tmp_path, lambda t: t["rows"][1].update({"no CoT)": None}))
    assert "table.name 'mini' must equal the file stem 'other'" in _bad(tmp_path, lambda t: None, name="other")


def test_sources_split_on_dots_unless_given_as_a_list(tmp_path):
    spec = load_spec(write_spec(tmp_path))
    assert spec.columns[0].source == ("closed_loop", "dev10", "driving_score")
    assert spec.columns[1].source == ("metrics", "val/l2_0.5s")
    assert [r.deterministic for r in spec.rows] == [False, False, True]
    assert spec.rows[0].paper == {"DS": 74.79, "L2": 0.3} and spec.rows[0].describe == {"type": "DINOv3"}


def test_every_repository_sweep_is_a_table_the_reports_read():
    """(That each row names an existing ablation, agent or bench: tests/test_sweep.py.)"""
    files = sorted((ROOT / "sweeps").glob("*.yaml"))
    assert files, "sweeps/ holds no table"
    specs = load_specs(ROOT / "sweeps")
    assert [s.name for s in specs] == [f.stem for f in files]
    assert all(s.rows and s.columns for s in specs)


def test_kept_records_are_copied_once_and_an_unreadable_one_is_named(tmp_path):
    from deepsight.reports.keep import keep_records
    from deepsight.reports.keep import main as keep_main

    runs, store = tmp_path / "runs", tmp_path / "store"
    good = runs / "train" / "full" / "seed0" / "results.json"
    good.parent.mkdir(parents=True)
    good.write_text(json.dumps({"status": "finished", "metrics": {"val/l2_avg": 0.5}}))
    bad = runs / "reference" / "expert" / "results.json"
    bad.parent.mkdir(parents=True)
    bad.write_text("{not json")
    (runs / "train" / "full" / "seed0" / "checkpoints").mkdir()  # not a record: never copied
    kept = keep_records(runs, store)
    assert kept.copied == ["train/full/seed0/results.json"] and kept.unchanged == 0
    assert len(kept.unreadable) == 1 and str(bad) in kept.unreadable[0]
    assert (store / "train" / "full" / "seed0" / "results.json").read_text() == good.read_text()
    assert sorted(p.name for p in store.rglob("*") if p.is_file()) == ["results.json"]
    assert keep_main(["--runs", str(runs), "--store", str(store)]) == 1  # the unreadable one: a failing status
    good.write_text(json.dumps({"status": "finished", "metrics": {"val/l2_avg": 0.4}}))  # a newer record
    assert keep_records(runs, store).copied == ["train/full/seed0/results.json"]


def test_figure_kinds_plot_what_the_spec_names(full, tmp_path):
    """table.figure: `curve` plots a column against a numeric describe key, `grouped` every
    column per row; a bad kind or a non-numeric x is a spec error naming the key."""
    import copy

    from matplotlib.figure import Figure as MplFigure

    from deepsight.reports.render import _curve, _grouped, render_png

    sweeps, runs = full
    spec = copy.deepcopy(SPEC)
    spec["table"]["describe"] = [{"key": "lam", "label": "lambda_world"}]
    for row, lam in zip(spec["table"]["rows"], ("2.0", "0.5", "1.0"), strict=True):
        row.pop("type")
        row["lam"] = lam
    spec["table"]["figure"] = {"kind": "curve", "x": "lam", "column": "DS"}
    result = collect_table(load_spec(write_spec(sweeps, spec)), runs)
    ax = MplFigure().subplots()
    _curve(ax, result)
    line = ax.lines[0]  # the measured curve: x sorted, means of each row
    assert list(line.get_xdata()) == [0.5, 1.0, 2.0]
    assert list(line.get_ydata()) == pytest.approx([np.mean(B_DS), 88.0, np.mean(A_DS)])
    render_png(result, tmp_path / "curve.png")
    assert (tmp_path / "curve.png").stat().st_size > 0

    spec["table"]["figure"] = {"kind": "grouped"}
    result = collect_table(load_spec(write_spec(sweeps, spec)), runs)
    ax = MplFigure().subplots()
    _grouped(ax, result)
    heights = [p.get_height() for p in ax.patches]
    assert heights == pytest.approx([np.mean(A_DS), np.mean(A_L2), np.mean(B_DS), np.mean(B_L2), 88.0])
    assert "1 cells missing" in ax.get_legend().get_title().get_text()  # the expert has no L2

    for bad, match in (({"kind": "pie"}, "figure.kind 'pie'"), ({"kind": "curve", "x": "nope"}, "figure.x 'nope'"),
                       ({"kind": "bars", "column": "XX"}, "figure.column 'XX'")):
        spec["table"]["figure"] = bad
        with pytest.raises(ReportSpecError, match=match):
            load_spec(write_spec(sweeps, spec))
    spec["table"]["figure"] = {"kind": "curve", "x": "lam"}
    spec["table"]["rows"][0]["lam"] = "big"
    with pytest.raises(ReportSpecError, match="row a: lam = 'big' is not a number"):
        load_spec(write_spec(sweeps, spec))


def test_training_curves_of_the_counted_records_are_drawn(full, tmp_path):
    """A record with `curves` (deepsight.train.training_curves) gives <table>_curves.png;
    a table whose records have none gets no curves figure."""
    sweeps, runs = full
    out = tmp_path / "out"
    assert [p.name for p in write_report(collect_table(load_specs(sweeps)[0], runs), out)] == \
        ["mini.md", "mini.tex", "mini.png"]
    for seed in (0, 1):
        path = runs / "train" / "run_a" / f"seed{seed}" / "results.json"
        record = json.loads(path.read_text())
        record["curves"] = {"train/loss": [[0, 3.0], [10, 2.0 - seed]], "val/l2_avg": [[10, 0.5]]}
        path.write_text(json.dumps(record))
    result = collect_table(load_specs(sweeps)[0], runs)
    assert sorted(result.curves) == ["a"] and sorted(result.curves["a"]) == [0, 1]
    written = write_report(result, out)
    assert written[-1] == out / "mini_curves.png" and written[-1].stat().st_size > 0


def test_the_readme_lists_every_file_with_its_command_commit_and_date(full, tmp_path):
    sweeps, runs = full
    out = tmp_path / "reports"
    out.mkdir()
    (out / "README.md").write_text("# reports/\n\nOur prose.\n")
    assert main(["--sweeps", str(sweeps), "--runs", str(runs), "--out", str(out), "--any-config"]) == 0
    text = (out / "README.md").read_text()
    assert text.startswith("# reports/\n\nOur prose.\n")  # the authors' text is kept
    lines = {ln.split("`")[1]: ln for ln in text.splitlines() if ln.startswith("| `")}
    assert sorted(lines) == ["mini.md", "mini.png", "mini.tex"]
    assert f"--runs {runs}" in lines["mini.md"] and " | mini | " in lines["mini.md"]
    assert re.search(r"\| [0-9a-f]{12}( \(dirty\))? \| \d{4}-\d\d-\d\d \|$", lines["mini.tex"]), lines["mini.tex"]
    write_spec(sweeps, name="other", spec={**SPEC, "table": {**SPEC["table"], "name": "other"}})
    assert main(["--sweeps", str(sweeps), "--runs", str(runs), "--out", str(out), "--any-config", "other"]) == 0
    text = (out / "README.md").read_text()
    names = [ln.split("`")[1] for ln in text.splitlines() if ln.startswith("| `")]
    assert names == ["mini.md", "mini.png", "mini.tex", "other.md", "other.png", "other.tex"]  # mini's kept
    assert text.count("<!-- files") == 1
