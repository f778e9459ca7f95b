"""Table sweeps (deepsight.sweep): a multirun over rows x seeds trains what is missing,
links rows of the same config to one run, drives each run closed loop into its
results.json, drives reference agents once, and does nothing more when run again."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from deepsight.evaluate import identity_hash
from tests.conftest import ROOT
from tests.test_train import ENCODERS, TINY


def smoke_sweep(tmp_path: Path) -> Path:
    spec = {
        "defaults": ["sweep_job", "_self_"],
        "routes": ["dev10"],
        "workers": 1,
        "train_overrides": [*TINY, *ENCODERS["none"], "logger=csv", "trainer.max_steps=2"],
        "eval_overrides": ["max_steps=12"],
        "wandb": {"mode": "offline"},  # the eval runs of each row's W&B group (offline: files only)
        "table": {
            "name": "smoke", "paper_label": "tab:smoke", "caption": "A smoke sweep.", "seeds": [0],
            "describe": [{"key": "method", "label": "Method"}],
            "columns": [{"key": "DS", "label": "DS", "source": "closed_loop.dev10.driving_score", "digits": 2,
                         "higher_better": True}],
            "rows": [{"id": "cs", "method": "Constant speed", "reference": "constant_speed", "paper": {}},
                     {"id": "a", "method": "Baseline", "run": "baseline", "paper": {"DS": 58.16}},
                     {"id": "b", "method": "No WM, no CoT", "run": "no_wm_no_cot", "paper": {}}],
            "claims": [{"text": "a beats the constant speed", "column": "DS", "better": "a", "worse": "cs"}],
            "notes": "smoke",
        },
        "hydra": {"sweeper": {"params": {"row": "cs,a,b", "seed": "0"}}},
    }
    d = tmp_path / "sweeps"
    d.mkdir()
    (d / "smoke.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
    return d


def run_sweep(sweeps: Path, tmp_path: Path, clips: Path) -> str:
    args = [sys.executable, "-m", "deepsight.sweep", "-m", "--config-dir", str(sweeps), "--config-name", "smoke",
            f"paths.clips={clips}", f"paths.cache={tmp_path / 'cache'}", f"paths.runs={tmp_path / 'runs'}"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done.stdout


def test_sweep_trains_links_drives_and_resumes(tmp_path, sim_clips):
    """The end-to-end path as a user runs it: clips -> sweep (train, drive) -> reports (~1 min)."""
    sweeps = smoke_sweep(tmp_path)
    out = run_sweep(sweeps, tmp_path, sim_clips)
    runs = tmp_path / "runs"
    base = runs / "train" / "baseline" / "seed0"
    twin = runs / "train" / "no_wm_no_cot" / "seed0"
    assert twin.is_symlink() and twin.resolve() == base.resolve(), out  # same config: trained once
    assert "linked, not trained again" in out
    rec = json.loads((base / "results.json").read_text())
    cl = rec["closed_loop"]["dev10"]
    assert cl["routes_evaluated"] == cl["routes_expected"] == 10
    assert 0.0 <= cl["driving_score"] <= 100.0 and cl["identity"] == identity_hash(json.loads((base / "closed_loop" / "dev10" / "evaluate.json").read_text()))
    assert "cot_trigger_rate" in cl["agent"] and Path(cl["dir"]).resolve() == (base / "closed_loop" / "dev10").resolve()
    metrics = json.loads((base / "closed_loop" / "dev10" / "metrics.json").read_text())
    assert cl["driving_score"] == metrics["driving_score"]
    wandb_runs = sorted((base / "closed_loop" / "dev10" / "wandb").glob("offline-run-*"))
    assert len(wandb_runs) == 1, wandb_runs  # one eval run in the row's group, beside the training run
    ref = json.loads((runs / "reference" / "constant_speed" / "results.json").read_text())
    assert ref["reference"] is True and ref["closed_loop"]["dev10"]["routes_evaluated"] == 10

    from deepsight.reports.__main__ import main as reports_main

    assert reports_main(["--sweeps", str(sweeps), "--runs", str(runs), "--out", str(tmp_path / "reports"),
                         "--override", f"paths.clips={sim_clips}"]) == 0  # the records are checked against the rows
    md = (tmp_path / "reports" / "smoke.md").read_text()
    ds_ref = ref["closed_loop"]["dev10"]["driving_score"]
    rows = {line.split("|")[1].strip(): line for line in md.split("## Paper")[0].splitlines() if line.startswith("| ")}
    assert f"{ds_ref:.2f} (det.)" in rows["cs"], md
    for r in ("a", "b"):  # one run, linked: the same figure in both rows
        assert f"{cl['driving_score']:.2f}" in rows[r] and "(n=1)" in rows[r], md

    stamp = (base / "results.json").stat().st_mtime_ns
    again = run_sweep(sweeps, tmp_path, sim_clips)  # a finished sweep: nothing trained or driven
    assert "evaluate: agent=" not in again, again[-2000:]
    assert (base / "results.json").stat().st_mtime_ns == stamp
    assert sorted((base / "closed_loop" / "dev10" / "wandb").glob("offline-run-*")) == wandb_runs  # none logged

    # the plan counts as done only what the jobs would keep: the same config, driven alike
    from hydra import initialize_config_dir

    from deepsight.sweep_plan import plan_sweep

    def plan(extra: list[str] = ()):
        cfg = compose_sweep(sweeps / "smoke.yaml", ["row=x", f"paths.clips={sim_clips}",
                                                    f"paths.cache={tmp_path / 'cache'}", f"paths.runs={runs}", *extra])
        with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
            return plan_sweep(cfg, [])

    p = plan()
    assert (p.trainings, p.drives, p.trained, p.driven, p.refused) == (0, {}, 1, 2, []), p.line()
    p = plan(["eval_overrides=['max_steps=13']"])  # other drive settings: both drives again
    assert (p.trainings, p.drives, p.trained, p.driven) == (0, {"dev10": 2}, 1, 0), p.line()
    body = (base / "results.json").read_text()
    other = json.loads(body)
    other["config"]["optim"]["lr"] = 0.5  # as if trained with another config under this name
    (base / "results.json").write_text(json.dumps(other))
    p = plan()
    assert p.refused == [str(runs / "train" / "baseline" / "seed0")] and "refused, trained with another" in p.line()
    assert (p.trainings, p.trained) == (0, 0), p.line()
    (base / "results.json").write_text(body)

    # the same sweep with other sim settings: the stored figures are not reused under them,
    # and the folder driven with the old ones is not resumed (a clear refusal)
    done = subprocess.run([sys.executable, "-m", "deepsight.sweep", "--config-dir", str(sweeps), "--config-name",
                           "smoke", "row=cs", "eval_overrides=['max_steps=13']", f"paths.clips={sim_clips}",
                           f"paths.cache={tmp_path / 'cache'}", f"paths.runs={runs}"],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert done.returncode != 0 and "evaluated with a different ['max_steps']" in done.stderr, done.stderr[-2000:]


def test_a_row_that_is_not_in_the_table_is_named(tmp_path):
    sweeps = smoke_sweep(tmp_path)
    done = subprocess.run([sys.executable, "-m", "deepsight.sweep", "--config-dir", str(sweeps), "--config-name",
                           "smoke", "row=zz", f"paths.runs={tmp_path / 'runs'}"],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert done.returncode != 0 and "row='zz' is not a row of the table (rows: ['cs', 'a', 'b'])" in done.stderr


def compose_sweep(sweep_file: Path, overrides: list[str] = ()):
    """A sweep file composed as `python -m deepsight.sweep --config-dir DIR --config-name
    NAME` composes it (conf/ on the search path), with its hydra node."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(sweep_file.parent), version_base="1.3"):
        return compose(sweep_file.stem, overrides=[f"hydra.searchpath=[file://{ROOT / 'conf'}]", *overrides],
                       return_hydra_config=True)


def test_every_sweep_file_composes_and_its_grid_matches_its_table():
    files = sorted((ROOT / "sweeps").glob("*.yaml"))
    assert files, "sweeps/ holds no table"
    for f in [*files, ROOT / "sweeps" / "demo" / "demo.yaml"]:  # make demo's sweep too
        cfg = compose_sweep(f, ["row=x"])
        grid = cfg.hydra.sweeper.params
        assert [str(r) for r in str(grid.row).split(",")] == [str(r.id) for r in cfg.table.rows], f
        assert [int(s) for s in str(grid.seed).split(",")] == list(cfg.table.seeds), f
        assert cfg.table.name == f.stem and cfg.sweep.size == ("demo" if f.parent.name == "demo" else "small"), f
        for r in cfg.table.rows:
            if r.get("run"):
                assert (ROOT / "conf" / "ablation" / f"{r.run}.yaml").is_file(), (f, r.run)
            elif r.get("reference"):
                assert (ROOT / "conf" / "agent" / f"{r.reference}.yaml").is_file(), (f, r.reference)
            else:
                assert (ROOT / "src" / "deepsight" / "bench" / f"{f.stem}.py").is_file(), (f, r.bench)
        for routes in cfg.routes:
            assert (ROOT / "conf" / "routes" / f"{routes}.yaml").is_file(), (f, routes)
        smoke = compose_sweep(f, ["row=x", "size=smoke"])  # one seed, its own folders
        assert str(smoke.hydra.sweeper.params.seed) == "0" and smoke.paths.runs.endswith("runs/smoke"), f


def test_the_plan_reads_the_grid_as_the_multirun_does(tmp_path):
    from deepsight.sweep_plan import grid, plan_sweep

    cfg = compose_sweep(ROOT / "sweeps" / "world_model.yaml", ["row=x", f"paths.root={tmp_path}"])
    assert grid(cfg, []) == [(r, s) for r in ("1", "2", "3", "4") for s in (0, 1, 2)]
    assert grid(cfg, ["row=2,4", "seed=1"]) == [("2", 1), ("4", 1)]
    assert grid(cfg, ["seed=range(0,2)"]) == [(r, s) for r in ("1", "2", "3", "4") for s in (0, 1)]
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        plan = plan_sweep(cfg, ["seed=0"])  # nothing there yet: every row trains, small's costs
    assert (plan.jobs, plan.trainings, plan.drives, plan.trained, plan.driven) == (4, 4, {"dev10": 4}, 0, 0)
    assert plan.seconds == 4 * 1320 + 4 * 120 and "expected 1 h 36 min" in plan.line(), plan.line()
    broken = tmp_path / "runs" / "train" / "vae_one" / "seed0" / "results.json"
    broken.parent.mkdir(parents=True)
    broken.write_text("{not json")
    from deepsight.sweep import SweepError

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"), \
            pytest.raises(SweepError, match=f"{broken}: unreadable run record"):
        plan_sweep(cfg, ["seed=0"])  # as the job would: the file named, nothing counted past it
    broken.unlink()
    bench = tmp_path / "runs" / "bench" / "latency" / "results.json"
    bench.parent.mkdir(parents=True)
    bench.write_text("[1, 2]")
    lat = compose_sweep(ROOT / "sweeps" / "latency.yaml", ["row=x", f"paths.root={tmp_path}"])
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        plan = plan_sweep(lat, [])
    assert plan.bench == 1 and f"counted as to do: {bench} (not a JSON object)" in plan.line(), plan.line()


def test_the_demo_sweep_trains_at_demo_size_in_its_own_folders():
    """make demo: its job composes the training it runs with size=demo, and the data and
    runs it makes stay out of the default recipe's folders (data/clips/embedded, runs/)."""
    from hydra import compose, initialize_config_dir

    from deepsight.sweep import path_overrides, table_spec

    job = compose_sweep(ROOT / "sweeps" / "demo" / "demo.yaml", ["row=full"])
    spec = table_spec(job)
    assert spec.size == "demo" and job.paths.runs.endswith("runs/demo")
    from deepsight.reports.spec import load_spec

    assert load_spec(ROOT / "sweeps" / "demo" / "demo.yaml").size == "demo"  # the report composes its rows so too
    assert load_spec(ROOT / "sweeps" / "world_model.yaml", "smoke").size == "smoke"
    assert load_spec(ROOT / "sweeps" / "world_model.yaml").size == "small"
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        train = compose("train", overrides=[*spec.run_overrides(spec.row("full"), 0), *path_overrides(job)])
        default = compose("train", overrides=["+ablation=full"])
    assert train.paths.data.endswith("data/demo") and train.paths.runs.endswith("runs/demo")
    assert train.data.clips.endswith("data/demo/clips/embedded") and train.data.clips != default.data.clips
    assert train.trainer.max_steps == 250 < default.trainer.max_steps
    assert len(train.data.collect) == 1 and "routes.generate.seeds_per_scenario=1" in train.data.collect[0]
    assert train.world.encoder.pretrain.clips == train.data.clips and train.world.encoder.pretrain.steps == 100
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):  # a size fits every row
        for f in sorted((ROOT / "conf" / "ablation").glob("*.yaml")):
            assert compose("train", overrides=[f"+ablation={f.stem}", "size=demo"]).trainer.max_steps == 250, f
            smoke = compose("train", overrides=[f"+ablation={f.stem}", "size=smoke"])
            assert smoke.trainer.max_steps == 4 and smoke.model.tiny_hidden == 64, f
            if smoke.world.get("encoder") is not None:  # its encoder pretrained 3 steps, whichever kind
                assert smoke.world.encoder.pretrain.steps == 3, f


def test_size_paper_names_each_local_path_it_needs():
    """size=paper has no default for the real weights and data: resolving the config names
    the key (before any work), and given them it is the paper's recipe."""
    import pytest
    from omegaconf import OmegaConf
    from omegaconf.errors import InterpolationResolutionError

    from deepsight.config import compose

    paper = ["+ablation=full", "size=paper", "model=qwen2_5_vl_3b", "data=bench2drive"]
    given = {"model.pretrained": "/m/qwen", "world.encoder.pretrained": "/m/dinov3", "data.clips": "/d/b2d"}
    for key in given:
        cfg = compose("train", [*paper, *(f"{k}={v}" for k, v in given.items() if k != key)])
        with pytest.raises(InterpolationResolutionError, match=f"set {key}=/path"):
            OmegaConf.to_container(cfg, resolve=True)
    cfg = OmegaConf.to_container(compose("train", [*paper, *(f"{k}={v}" for k, v in given.items())]), resolve=True)
    assert cfg["model"]["backbone"] == "qwen2_5_vl_3b" and cfg["optim"]["lr"] == 2e-5
    assert (cfg["model"]["pretrained"], cfg["world"]["encoder"]["pretrained"], cfg["data"]["clips"]) == tuple(given.values())


@pytest.mark.timeout(1500)  # ~3.5 min alone here; the suite's 600 s cap failed it on a loaded 2-core machine
def test_every_table_at_smoke_size_end_to_end(tmp_path):
    """size=smoke: each sweeps/<table>.yaml runs as `make sweeps SIZE=smoke` runs it (sim ->
    two collected clips -> CoT, targets, caches -> tiny trainings -> two-route drives and the
    benchmark -> records), the plan printed first counts what is left, rows of one config
    train once, and `make reports SIZE=smoke` writes every table (~3 min)."""
    env = {**os.environ, "DEEPSIGHT_ROOT": str(tmp_path), "WANDB_MODE": "disabled"}
    tables = sorted(f.stem for f in (ROOT / "sweeps").glob("*.yaml"))
    # latency reads full's eval CoT rate; nuscenes needs the nuScenes data, which no test has
    # (its table is still written below, every cell saying why it is empty)
    order = [t for t in tables if t not in ("latency", "nuscenes")] + ["latency"]
    for table in order:
        done = subprocess.run([sys.executable, "-m", "deepsight.sweep", "-m", "--config-dir", str(ROOT / "sweeps"),
                               "--config-name", table, "size=smoke"], capture_output=True, text=True, timeout=600,
                              cwd=tmp_path, env=env)
        assert done.returncode == 0, table + done.stdout[-3000:] + done.stderr[-3000:]
        assert done.stdout.startswith(f"sweep {table} (size=smoke): "), done.stdout[:500]
        plan = done.stdout.splitlines()[0]
        if table == "lambda_world":  # the first: nothing there yet
            assert "to do: 3 trainings, 3 dev10 drives; 0 runs and 0 drives already done; expected 39 s" in plan, plan
        if table == "main_results":  # full was trained by lambda_world (as lambda_1) and is not counted again
            assert "to do: 2 trainings, 5 eval drives; 1 runs and 0 drives already done; expected 35 s" in plan, plan
    runs = tmp_path / "runs" / "smoke"
    real = {p.parent.name: p.resolve().parent.name for p in (runs / "train").glob("*/seed0")}
    assert len(set(real.values())) == 10, real  # the distinct configs of all tables, trained once each
    # one config under four names and one under two: the first trained, the others linked
    assert len({real[n] for n in ("full", "dino_five", "bev_view", "lambda_1")}) == 1, real
    assert real["no_wm_no_cot"] == real["baseline"] and len(real) == 14, real
    full = json.loads((runs / "train" / "full" / "seed0" / "results.json").read_text())
    cl = full["closed_loop"]["eval"]
    assert cl["routes_expected"] == cl["routes_evaluated"] == 2 and cl["agent"]["replans"] > 0  # size=smoke: 2 routes

    plan = subprocess.run([sys.executable, "-m", "deepsight.sweep_plan", "--config-dir", str(ROOT / "sweeps"),
                           "--config-name", "world_model", "size=smoke"], capture_output=True, text=True, timeout=300,
                          cwd=tmp_path, env=env)
    assert "to do: 0 trainings; 4 runs and 4 drives already done; expected 0 s" in plan.stdout, plan.stdout

    from deepsight.reports.__main__ import main as reports_main

    out = tmp_path / "reports"
    assert reports_main(["--sweeps", str(ROOT / "sweeps"), "--runs", str(runs), "--out", str(out), "--size", "smoke",
                         "--override", f"paths.root={tmp_path}"]) == 0
    for table in tables:
        for ext in ("md", "tex", "png"):
            assert (out / f"{table}.{ext}").stat().st_size > 0, (table, ext)
    # the records kept (reports/records on the real tree) rebuild the same tables without runs/
    from deepsight.reports.keep import keep_records

    kept = keep_records(runs, tmp_path / "records")
    assert len(kept.copied) == 14 + 2 + 1 and not kept.unreadable, kept  # 14 run names, 2 references, 1 bench
    assert keep_records(runs, tmp_path / "records").unchanged == len(kept.copied)  # nothing new: nothing written
    again = tmp_path / "reports_from_records"
    assert reports_main(["--sweeps", str(ROOT / "sweeps"), "--runs", str(tmp_path / "records"), "--out", str(again),
                         "--size", "smoke", "--override", f"paths.root={tmp_path}"]) == 0
    for table in tables:
        def measured(md: Path) -> list[str]:
            return [x for x in md.read_text().split("## Paper")[0].splitlines() if x.startswith("| ")]
        assert measured(again / f"{table}.md") == measured(out / f"{table}.md"), table
    md = (out / "main_results.md").read_text()
    expert = json.loads((runs / "reference" / "expert" / "results.json").read_text())["closed_loop"]["eval"]
    row = next(x for x in md.splitlines() if x.startswith("| expert |"))
    assert f"{expert['driving_score']:.2f} (det.)" in row, row
    row = next(x for x in md.splitlines() if x.startswith("| full |"))
    assert f"{cl['driving_score']:.2f}" in row and "(n=1 of 3; 2 not trained)" in row, row  # one seed, said so


def test_the_latency_table_is_measured_once_and_reported(tmp_path, capsys):
    """Bench rows: the first row's job runs deepsight.bench.latency into runs/bench/latency,
    the other rows' jobs measure nothing, the record is measured again when the evaluation
    it takes its CoT rate from changes, and the report reads each row from that record."""
    runs = tmp_path / "runs"
    evaluation = tmp_path / "eval"
    evaluation.mkdir()
    (evaluation / "metrics.json").write_text(json.dumps({"agent": {"cot_trigger_rate": 0.25}}))
    args = f"bench_args=[--repeats,'1',--warmup,'0',--threads,'1',--eval-dir,'{evaluation}']"

    def job(row: str) -> str:
        done = subprocess.run([sys.executable, "-m", "deepsight.sweep", "--config-dir", str(ROOT / "sweeps"),
                               "--config-name", "latency", f"row={row}", args, f"paths.runs={runs}"],
                              capture_output=True, text=True, timeout=600, cwd=ROOT)
        assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
        return done.stdout

    assert "sweep: bench latency ->" in job("baseline")
    record = json.loads((runs / "bench" / "latency" / "results.json").read_text())
    assert record["rows"]["adaptive"]["cot_rate"] == 0.25 and record["inputs"]["cot_rate"] == 0.25
    assert "measured with the others" in job("adaptive")
    assert "not measured again" in job("baseline")
    (evaluation / "metrics.json").write_text(json.dumps({"agent": {"cot_trigger_rate": 0.5}}))
    assert "inputs changed" in job("baseline")
    record = json.loads((runs / "bench" / "latency" / "results.json").read_text())
    assert record["rows"]["adaptive"]["cot_rate"] == 0.5 and "commit" in record["git"]

    from deepsight.reports.__main__ import main as reports_main

    out = tmp_path / "reports"
    assert reports_main(["--sweeps", str(ROOT / "sweeps"), "--runs", str(runs), "--out", str(out), "latency"]) == 0
    md = (out / "latency.md").read_text()
    for row, r in record["rows"].items():
        line = next(x for x in md.splitlines() if x.startswith(f"| {row} |"))
        assert f"{r['total_ms']:.1f} (1 run)" in line and f"{r['added_pct']:.2f} (1 run)" in line, line
    assert "Latent world queries add less time than FSDrive-style autoregressive codes (Add. Time %: row wm_no_cot " \
           "over row vae_five): **holds**" in md
