"""One job of a paper-table sweep: train a row's run if it is missing, evaluate it closed
loop on the table's route sets, and write the figures into the run's results.json.

    python -m deepsight.sweep -m --config-dir sweeps --config-name world_model   # every row x seed
    python -m deepsight.sweep --config-dir sweeps --config-name world_model row=2 seed=0
    make sweep-world_model                                                        # the same as the first

Each `sweeps/<table>.yaml` is a Hydra config: `table:` (rows, columns, claims; read by
`deepsight.reports`), `routes:` (the route sets every row is driven on) and the multirun
grid in `hydra.sweeper.params` (row ids x seeds). A job does only what is missing, so a
killed sweep started again resumes:

- trained rows (`run: NAME`, an ablation of conf/ablation/): the run is
  `runs/train/NAME/seed<k>`, trained by `deepsight.train.train` (a finished run of the same
  config is reused, one of another config refused). When another ablation name already
  holds a finished run of exactly this config (same `config_hash`: e.g. `dino_five` and
  `full`), the folder becomes a link to it instead of a second training: each distinct
  config trains once per seed.
- reference rows (`reference: AGENT`, conf/agent/): deterministic, driven once (the
  first seed's job) into `runs/reference/AGENT/`.
- benchmark rows (`bench: ROW`, e.g. the latency table): `python -m
  deepsight.bench.<table> <bench_args>` measures every row once into
  `runs/bench/<table>/results.json`.

Closed-loop figures land in `results.json` under `closed_loop.<routes>` (the summary of
the evaluation's metrics.json, its folder, and the hash of what drove it); an entry whose
evaluation is complete and whose agent, checkpoint, routes and sim are unchanged is not
driven again. Local
parallelism: `hydra/launcher=joblib`; SLURM: `hydra/launcher=submitit_slurm` (see
sweeps/README.md).
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

import hydra
from hydra import compose
from omegaconf import DictConfig, OmegaConf

import deepsight.schemas  # noqa: F401  (registers the training config's schemas)
from deepsight.atomic import write_json_atomic
from deepsight.evaluate import evaluation_identity, identity_hash, run_evaluation
from deepsight.reports.collect import bench_record
from deepsight.reports.spec import ReportSpecError, Row, TableSpec, parse_spec
from deepsight.runinfo import config_hash, git_state
from deepsight.train import existing_clips_fingerprint, train

log = logging.getLogger(__name__)
CONF = str(Path(__file__).resolve().parents[2] / "conf")
SUMMARY_KEYS = ("driving_score", "route_completion", "infraction_score", "success_rate", "efficiency",
                "comfortness", "abilities", "routes_evaluated", "routes_expected", "missing_routes")


class SweepError(ValueError):
    """A sweep file or job that cannot run; names the file, row or key."""


def size_settings(cfg: DictConfig) -> DictConfig:
    """What the job's size changes in the sweep: the `sweep:` node of conf/size/<size>.yaml."""
    if cfg.get("sweep") is None or cfg.sweep.get("size") is None:
        raise SweepError("the sweep has no size settings: conf/size/<size>.yaml must hold a sweep: node naming "
                         "its size (see conf/size/smoke.yaml)")
    return cfg.sweep


def table_spec(cfg: DictConfig) -> TableSpec:
    """The sweep file's table, checked by the parser `deepsight.reports` uses (so the job
    and the report read a row the same way), with this job's size, train_overrides and
    benchmark arguments (the file's, then its size's)."""
    if cfg.get("table") is None:
        raise SweepError("no table: run a sweep file, e.g. python -m deepsight.sweep -m --config-dir sweeps "
                         "--config-name world_model")
    node = {"table": OmegaConf.to_container(cfg.table, resolve=True), "size": str(size_settings(cfg).size),
            "train_overrides": OmegaConf.to_container(cfg.train_overrides, resolve=True),
            "bench_args": [*OmegaConf.to_container(cfg.bench_args, resolve=True),
                           *size_settings(cfg).get("bench_args", [])]}
    try:
        return parse_spec(node, Path(f"sweeps/{cfg.table.get('name')}.yaml"))
    except ReportSpecError as e:
        raise SweepError(str(e)) from e


def find_row(spec: TableSpec, row_id: Any) -> Row:
    ids = [r.id for r in spec.rows]
    if str(row_id) not in ids:
        raise SweepError(f"sweep {spec.name}: row={row_id!r} is not a row of the table (rows: {ids})")
    return spec.row(str(row_id))


def closed_loop_summary(eval_dir: Path, identity: str) -> dict[str, Any]:
    """What results.json keeps of an evaluation: the headline figures, the model agent's
    CoT rate and latency, where the routes are, and what drove them (`identity`: the hash
    of `evaluate.evaluation_identity`: agent, checkpoint, route list, sim, step cap)."""
    body = json.loads((eval_dir / "metrics.json").read_text())
    out = {k: body[k] for k in SUMMARY_KEYS if k in body}
    if "agent" in body:
        a = body["agent"]
        out["agent"] = {k: a[k] for k in ("cot_trigger_rate", "latency_s", "decode_failures", "replans") if k in a}
    out["dir"] = str(eval_dir)
    out["identity"] = identity
    return out


def is_current(entry: dict[str, Any] | None, identity: str) -> bool:
    """A stored closed-loop entry that needs no new drive: complete, and driven by the same
    agent, checkpoint, routes and sim as this job would drive it."""
    return bool(entry) and entry.get("routes_evaluated") == entry.get("routes_expected") \
        and entry.get("identity") == identity


def evaluate_into(record_path: Path, record: dict[str, Any], eval_cfg: DictConfig, eval_dir: Path,
                  agent_name: str, routes: str, on_driven: Any = None) -> dict[str, Any]:
    """Drive `routes` (if not current) and store the summary under closed_loop.<routes>;
    `on_driven(entry)` after a new summary (the W&B eval run)."""
    entry = record.get("closed_loop", {}).get(routes)
    identity = drive_identity(eval_cfg, agent_name)
    if is_current(entry, identity):
        log.info("%s: closed_loop.%s is complete for this agent and checkpoint: not driven again", record_path, routes)
        return entry
    run_evaluation(eval_cfg, eval_dir, agent_name, routes)  # resumes the routes its folder already holds
    record = json.loads(record_path.read_text()) if record_path.is_file() else record  # re-read: another job may write
    record.setdefault("closed_loop", {})[routes] = closed_loop_summary(eval_dir, identity)
    write_json_atomic(record_path, record)
    if on_driven is not None:
        on_driven(record["closed_loop"][routes])
    return record["closed_loop"][routes]


def path_overrides(cfg: DictConfig) -> list[str]:
    """The sweep's own paths (as resolved here), handed to the configs it composes."""
    return [f"paths.{k}={cfg.paths[k]}" for k in cfg.paths]


def eval_config(cfg: DictConfig, agent: str, routes: str, out: Path, extra: list[str]) -> DictConfig:
    """The evaluation of `routes` by `agent`: the size's route cap and overrides, then `extra`."""
    size = size_settings(cfg)
    cap = [f"max_routes={size.max_routes}"] if size.get("max_routes") is not None else []
    return compose("evaluate", overrides=[f"agent={agent}", f"routes={routes}", f"out={out}", "video=none",
                                          f"workers={cfg.workers}", *path_overrides(cfg), *cap,
                                          *size.get("eval_overrides", []), *extra])


def trained_eval(cfg: DictConfig, real: Path, routes: str) -> tuple[DictConfig, Path]:
    """The evaluation of a trained run (its own folder, a linked run resolved) on `routes`,
    and the folder it drives into."""
    out = real / "closed_loop" / routes
    return eval_config(cfg, "deepsight", routes, out, [f"agent.run={real}", *cfg.eval_overrides]), out


def reference_eval(cfg: DictConfig, reference: str, routes: str) -> tuple[DictConfig, Path]:
    """The evaluation of a reference agent on `routes`, and the folder it drives into."""
    out = Path(cfg.paths.runs) / "reference" / reference / routes
    return eval_config(cfg, reference, routes, out, list(cfg.eval_overrides)), out


def drive_identity(eval_cfg: DictConfig, agent_name: str) -> str:
    """The hash a closed_loop entry of this evaluation carries (`is_current` compares it)."""
    return identity_hash(evaluation_identity(eval_cfg, agent_name))


def shared_run(runs: Path, seed: int, want: str, name: str) -> Path | None:
    """A finished run under another name whose config hash is `want`, for this seed."""
    for f in sorted(runs.glob(f"train/*/seed{seed}/results.json")):
        if f.parent.parent.name == name or f.parent.is_symlink():
            continue
        try:
            rec = json.loads(f.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise SweepError(f"{f}: unreadable run record ({e}); fix or remove it") from e
        # the hash of the recorded config as it reads today (keys added since filled in), not the stored one
        if rec.get("status") == "finished" and config_hash(rec.get("config") or {}, rec.get("data_fingerprint")) == want:
            return f.parent
    return None


def wandb_group(spec: TableSpec, row: Row) -> str:
    return f"{spec.name}-row{row.id}"


def log_eval(cfg: DictConfig, spec: TableSpec, row: Row, routes: str, entry: dict[str, Any], out: Path) -> None:
    """One W&B run of job type eval in the row's group: the closed-loop summary's numbers."""
    if not cfg.wandb.enabled:
        return
    import wandb

    scalars = {f"closed_loop/{routes}/{k}": v for k, v in entry.items() if isinstance(v, int | float)}
    scalars.update({f"closed_loop/{routes}/ability/{k}": v for k, v in (entry.get("abilities") or {}).items()
                    if isinstance(v, int | float)})
    name = f"{row.run or row.reference}-seed{cfg.seed}-{routes}" if row.run else f"{row.reference}-{routes}"
    run = wandb.init(project=cfg.wandb.project, group=wandb_group(spec, row), job_type="eval", name=name,
                     tags=[spec.name, routes], mode=cfg.wandb.mode, dir=str(out), reinit="finish_previous",
                     config={"table": spec.name, "row": row.id, "seed": int(cfg.seed), "routes": routes,
                             "identity": entry.get("identity")})
    run.log(scalars)
    run.finish()


def run_trained(cfg: DictConfig, spec: TableSpec, row: Row) -> None:
    runs = Path(cfg.paths.runs)
    tcfg = compose("train", overrides=[*spec.run_overrides(row, int(cfg.seed)), *path_overrides(cfg)])
    if tcfg.logger.get("wandb") is not None:  # the W&B group and tags: neutral keys (the run is the same)
        tcfg.logger.wandb.group, tcfg.logger.wandb.tags = wandb_group(spec, row), [spec.name]
    if tcfg.name != row.run:
        raise SweepError(f"conf/ablation/{row.run}.yaml sets name={tcfg.name!r}: a row's run must be named as its "
                         "ablation file (the reports look runs up by that name)")
    run_dir = runs / "train" / row.run / f"seed{cfg.seed}"
    if not (run_dir / "results.json").is_file() and not run_dir.is_symlink():
        twin = shared_run(runs, int(cfg.seed), config_hash(tcfg, existing_clips_fingerprint(tcfg)), row.run)
        if twin is not None and not run_dir.exists():
            run_dir.parent.mkdir(parents=True, exist_ok=True)
            run_dir.symlink_to(Path("..") / twin.parent.name / twin.name)  # relative: runs/ may move
            print(f"sweep: {run_dir} is the same config as {twin}: linked, not trained again")
    train(tcfg, run_dir)  # trains, or returns a finished run (a linked one too) only if it is this config
    real = Path(os.path.relpath(run_dir.resolve()))  # a linked run is driven under its own path
    record_path = real / "results.json"
    record = json.loads(record_path.read_text())
    for routes in cfg.routes:
        ecfg, out = trained_eval(cfg, real, routes)
        entry = evaluate_into(record_path, record, ecfg, out, "deepsight", routes,
                              on_driven=lambda e, r=routes, o=out: log_eval(cfg, spec, row, r, e, o))
        record = json.loads(record_path.read_text())
        print(f"sweep: {row.run} seed {cfg.seed} on {routes}: DS {entry['driving_score']:.2f} "
              f"SR {entry['success_rate']:.1f} -> {record_path}")


def run_reference(cfg: DictConfig, spec: TableSpec, row: Row) -> None:
    seeds = list(spec.seeds)
    if int(cfg.seed) != int(seeds[0]):
        print(f"sweep: reference {row.reference} is deterministic: driven by the seed-{seeds[0]} job only")
        return
    ref_dir = Path(cfg.paths.runs) / "reference" / row.reference
    record_path = ref_dir / "results.json"
    record = json.loads(record_path.read_text()) if record_path.is_file() else \
        {"name": row.reference, "reference": True}
    ref_dir.mkdir(parents=True, exist_ok=True)
    for routes in cfg.routes:
        ecfg, out = reference_eval(cfg, row.reference, routes)
        entry = evaluate_into(record_path, record, ecfg, out, row.reference, routes,
                              on_driven=lambda e, r=routes: log_eval(cfg, spec, row, r, e, ref_dir / r))
        record = json.loads(record_path.read_text())
        print(f"sweep: reference {row.reference} on {routes}: DS {entry['driving_score']:.2f} -> {record_path}")


def run_bench(cfg: DictConfig, spec: TableSpec, row: Row) -> None:
    """A table of benchmark rows (e.g. latency) is `python -m deepsight.bench.<table>
    <bench_args>`, measured once (by the job of its first row and seed) into
    runs/bench/<table>/results.json. A record made with the same arguments and the same
    inputs (the module's optional `inputs(argv)`, e.g. the CoT rate an --eval-dir gives)
    is kept; the record also stores the commit that measured it."""
    import importlib

    first = next(r for r in spec.rows if r.bench is not None)
    if row.id != first.id or int(cfg.seed) != int(spec.seeds[0]):
        print(f"sweep: bench row {row.bench}: measured with the others by the job of row {first.id}, "
              f"seed {spec.seeds[0]}")
        return
    path = bench_record(Path(cfg.paths.runs), spec)
    args = list(spec.bench_args)
    try:
        before = json.loads(path.read_text()) if path.is_file() else {}
    except ValueError as e:
        raise SweepError(f"{path}: unreadable benchmark record ({e}); fix or remove it") from e
    try:
        bench = importlib.import_module(f"deepsight.bench.{spec.name}")
    except ModuleNotFoundError as e:
        raise SweepError(f"sweeps/{spec.name}.yaml has bench rows but there is no deepsight.bench.{spec.name}") from e
    command = f"python -m deepsight.bench.{spec.name} {' '.join(args)}"
    try:  # SystemExit: the bench's own argument errors (e.g. an --eval-dir without metrics.json)
        stamp = bench.inputs(args) if hasattr(bench, "inputs") else {}
        if before.get("argv") == args and before.get("inputs", {}) == stamp:
            print(f"sweep: {path} was measured with these arguments and inputs: not measured again")
            return
        if before.get("argv") == args:
            print(f"sweep: {path}: inputs changed ({before.get('inputs')} -> {stamp}): measuring again")
        out = bench.main(args)
    except SystemExit as e:
        raise SweepError(f"{command}: {e}") from e
    write_json_atomic(path, {"name": spec.name, "argv": args, "inputs": stamp, "status": "finished",
                             "git": git_state(), **out})
    print(f"sweep: bench {spec.name} -> {path}")


def job_threads(n_jobs: int | None, cores: int | None = None) -> int | None:
    """Torch threads for each of `n_jobs` local jobs running at once (joblib's n_jobs; -1 =
    one per core): the cores shared out, at least one each; None for one job at a time
    (torch's default, every core). Jobs that each spin a thread per core on shared cores run
    several times slower than one-thread jobs (`python -m deepsight.bench.threads`)."""
    cores = cores or os.cpu_count() or 1
    if n_jobs is None or n_jobs == 1:
        return None
    n = cores if n_jobs < 0 else n_jobs
    return max(1, cores // n)


def _launcher_jobs() -> int | None:
    from hydra.core.hydra_config import HydraConfig

    try:
        n = HydraConfig.get().launcher.get("n_jobs")
    except ValueError:  # not under Hydra (a direct call)
        return None
    return None if n is None else int(n)


@hydra.main(config_path=CONF, config_name="sweep_job", version_base="1.3")
def main(cfg: DictConfig) -> None:
    spec = table_spec(cfg)
    row = find_row(spec, cfg.row)
    print(f"sweep {spec.name}: row {row.id} seed {cfg.seed} routes {list(cfg.routes)}")
    if (threads := job_threads(_launcher_jobs())) is not None:  # a training's own `threads=` still wins
        import torch

        torch.set_num_threads(threads)
        print(f"sweep: {_launcher_jobs()} jobs at once: {threads} torch thread(s) each")
    {"run": run_trained, "reference": run_reference, "bench": run_bench}[row.kind](cfg, spec, row)


if __name__ == "__main__":
    main()
