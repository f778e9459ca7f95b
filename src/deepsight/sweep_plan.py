"""What a table sweep will do, and how long it should take, printed before it starts.

`deepsight.sweep`'s multirun calls `ExpectedTime.on_multirun_start` (a Hydra callback,
conf/sweep_job.yaml) once, before its first job. It lists the grid's jobs (row x seed, the
command line's `row=`/`seed=` included), counts what is already done the way the jobs
decide it (a finished run record of the same config, else named as refused; a complete
`closed_loop.<routes>` entry driven as the job would drive it now; a benchmark record of
the same arguments), counts rows of one config once (the sweep links them), and
multiplies what is left by the size's measured costs (`sizes.<size>.cost_s`). It reads
records and composes configs; it trains and drives nothing. The same, without starting:

    python -m deepsight.sweep_plan --config-name world_model [size=smoke] [seed=0]
    make plan-world_model SIZE=smoke
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from deepsight.data.clips import clip_source, folder_fingerprint
from deepsight.reports.collect import bench_record
from deepsight.runinfo import config_hash
from deepsight.sweep import (
    CONF,
    drive_identity,
    is_current,
    path_overrides,
    reference_eval,
    shared_run,
    size_settings,
    table_spec,
    trained_eval,
)


@dataclass
class SweepPlan:
    """The work a sweep has left; `seconds` is None where a cost is not measured."""

    table: str
    size: str
    jobs: int
    trainings: int = 0  # distinct configs x seeds still to train
    trained: int = 0  # runs already finished (their rows are not trained again)
    drives: dict[str, int] = field(default_factory=dict)  # route set -> drives still to do
    driven: int = 0  # closed-loop entries already complete
    bench: int = 0  # 1: the benchmark is still to measure
    seconds: float | None = None
    unmeasured: list[str] = field(default_factory=list)  # the stages with no measured cost
    unreadable: list[str] = field(default_factory=list)  # records that could not be read (counted as to do)
    refused: list[str] = field(default_factory=list)  # finished runs of another config: their jobs will refuse them

    def line(self) -> str:
        left = [f"{self.trainings} trainings"] + [f"{n} {r} drives" for r, n in sorted(self.drives.items())]
        if self.bench:
            left.append("1 benchmark")
        done = f"{self.trained} runs and {self.driven} drives already done"
        if self.seconds is None:
            when = f"expected time unknown ({', '.join(self.unmeasured)} not measured at size={self.size})"
        else:
            when = f"expected {_hms(self.seconds)} run one job at a time on the 2-core laptop"
        bad = f"; unreadable records, counted as to do: {', '.join(self.unreadable)}" if self.unreadable else ""
        if self.refused:
            bad += (f"; refused, trained with another config (move them or give another name): "
                    f"{', '.join(self.refused)}")
        return f"sweep {self.table} (size={self.size}): {self.jobs} jobs; to do: {', '.join(left)}; {done}; {when}{bad}"


def _hms(s: float) -> str:
    if s < 90:
        return f"{round(s)} s"
    h, m = divmod(round(s / 60), 60)
    return f"{h} h {m:02d} min" if h else f"{m} min"


def grid(config: DictConfig, task: list[str] | None = None) -> list[tuple[str, int]]:
    """(row id, seed) of every job: the file's `hydra.sweeper.params`, then the command
    line's (`task`; default: the multirun's `hydra.overrides.task`)."""
    params = {str(k): str(v) for k, v in (config.hydra.sweeper.params or {}).items()}
    for o in config.hydra.overrides.task if task is None else task:
        key, _, value = str(o).partition("=")
        if key in ("row", "seed"):
            params[key] = value
    values: dict[str, list[str]] = {}
    for o in OverridesParser.create().parse_overrides([f"{k}={params[k]}" for k in ("row", "seed") if k in params]):
        values[o.key_or_group] = list(o.sweep_string_iterator()) if o.is_sweep_override() \
            else [o.get_value_element_as_str()]
    rows = values["row"] if "row" in values else [str(config.row)]
    seeds = values["seed"] if "seed" in values else [str(config.seed)]
    return [(r, int(s)) for r in rows for s in seeds]


def _record(path: Path, plan: SweepPlan) -> dict[str, Any]:
    """The record at `path` ({} when there is none); an unreadable one counts as not done
    and is named in the plan (the job itself then refuses it with the reason)."""
    try:
        body = json.loads(path.read_text()) if path.is_file() else {}
    except (OSError, ValueError) as e:
        plan.unreadable.append(f"{path} ({type(e).__name__})")
        return {}
    if not isinstance(body, dict):
        plan.unreadable.append(f"{path} (not a JSON object)")
        return {}
    return body


def _count_drive(plan: SweepPlan, record: dict[str, Any], routes: str, identity: Callable[[], str]) -> None:
    """A drive is done when its closed_loop entry is complete and driven as the job would
    drive it now (`identity()`: agent, checkpoint, routes, sim, step cap): an entry of other
    settings is driven again."""
    entry = (record.get("closed_loop") or {}).get(routes)
    if entry and is_current(entry, identity()):
        plan.driven += 1
    else:
        plan.drives[routes] = plan.drives.get(routes, 0) + 1


def plan_sweep(config: DictConfig, task: list[str] | None = None) -> SweepPlan:
    """The sweep `config` (a sweep file composed with its command line) as work left."""
    spec = table_spec(config)
    size = size_settings(config)
    jobs = grid(config, task)
    runs = Path(config.paths.runs)
    plan = SweepPlan(table=spec.name, size=spec.size, jobs=len(jobs))
    routes = [str(r) for r in config.routes]
    to_train: set[tuple[str, int]] = set()
    fingerprint = cache(folder_fingerprint)  # one scan per clip source
    drive_keys: set[tuple[str, str]] = set()
    for row_id, seed in jobs:
        row = spec.row(row_id) if row_id in {r.id for r in spec.rows} else None
        if row is None:
            continue  # the job names it
        if row.bench is not None:
            rec = _record(bench_record(runs, spec), plan)
            plan.bench = int(rec.get("argv") != list(spec.bench_args))
        elif row.reference is not None:
            rec = _record(runs / "reference" / row.reference / "results.json", plan)
            for r in routes:
                if (row.reference, r) in drive_keys:
                    continue
                drive_keys.add((row.reference, r))
                _count_drive(plan, rec, r, lambda r=r, ref=row.reference: drive_identity(
                    reference_eval(config, ref, r)[0], ref))
        else:
            tcfg = compose("train", overrides=[*spec.run_overrides(row, seed), *path_overrides(config)])
            want = config_hash(tcfg, fingerprint(*clip_source(tcfg.data)))
            if (want, seed) in to_train:
                continue  # rows of one config train (and drive) once
            to_train.add((want, seed))
            own = runs / "train" / row.run / f"seed{seed}"
            twin = None if (own / "results.json").is_file() else shared_run(runs, seed, want, row.run)
            rec = _record((twin or own) / "results.json", plan)
            finished = rec.get("status") == "finished"
            if finished and config_hash(rec.get("config") or {}, rec.get("data_fingerprint")) != want:
                plan.refused.append(str(own))  # the job refuses a run of another config: nothing below is done
                continue
            if finished:
                plan.trained += 1
            else:
                plan.trainings += 1
            real = Path(os.path.relpath((twin or own).resolve()))  # as the job drives it
            for r in routes:
                _count_drive(plan, rec if finished else {}, r,
                             lambda r=r, real=real: drive_identity(trained_eval(config, real, r)[0], "deepsight"))
    cost = size.get("cost_s") or {}
    total, unmeasured = 0.0, []
    for stage, n in [("train", plan.trainings), *plan.drives.items(), ("bench", plan.bench)]:
        if not n:
            continue
        if cost.get(stage) is None:
            unmeasured.append(stage)
        else:
            total += n * float(cost[stage])
    plan.unmeasured = unmeasured
    plan.seconds = None if unmeasured else total
    return plan


class ExpectedTime(Callback):
    """Prints `plan_sweep`'s line before a sweep's first job (a bad sweep file is left to
    the jobs, which name the key)."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        try:
            plan = plan_sweep(config)
        except Exception as e:  # noqa: BLE001 - an estimate must never stop a sweep
            print(f"sweep: no time estimate ({type(e).__name__}: {e})")
            return
        print(plan.line(), flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deepsight.sweep_plan",
                                     description="What a table sweep has left and its expected wall time.")
    parser.add_argument("--config-dir", default="sweeps", help="the folder of sweep files (default: sweeps)")
    parser.add_argument("--config-name", required=True, help="a sweep file's name, e.g. world_model")
    parser.add_argument("overrides", nargs="*", help="the sweep's overrides, e.g. size=smoke seed=0")
    args = parser.parse_args(argv)
    sweeps = Path(args.config_dir).resolve()
    if not (sweeps / f"{args.config_name}.yaml").is_file():
        print(f"error: {sweeps / args.config_name}.yaml: no such sweep file", file=sys.stderr)
        return 2
    grid_args = [o for o in args.overrides if o.partition("=")[0] in ("row", "seed")]  # sweep values: the grid's
    rest = [o for o in args.overrides if o not in grid_args]
    with initialize_config_dir(config_dir=str(sweeps), version_base="1.3"):  # conf/ as deepsight.sweep's app has it
        config = compose(args.config_name, overrides=[f"hydra.searchpath=[file://{CONF}]", *rest],
                         return_hydra_config=True)
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):  # the rows' training configs
        print(plan_sweep(config, [*config.hydra.overrides.task, *grid_args]).line())
    return 0


if __name__ == "__main__":
    sys.exit(main())
