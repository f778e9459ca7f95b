"""Closed-loop evaluation in the embedded world, scored exactly as Bench2Drive scores.

    python -m deepsight.evaluate agent=expert routes=dev10 [workers=2] [out=DIR] [sim.route_timeout_s=...]

Runs every route of the set (a process pool of `workers`, tqdm progress), writing what a
Bench2Drive evaluation writes into `out` (default: the Hydra run dir,
runs/evaluate/<time>/):

    results/RouteScenario_<id>_rep0.json     {"_checkpoint": {"records": [record]}}
    metric/<save_name>/metric_info.json      the per-step comfort log
    merged.json                              `merge_records` of all records
    metrics.json                             every figure (`Bench2DriveMetrics.to_dict`)
    failures.json                            routes that raised, with their errors (if any)

then prints `format_table`. Resumable: a route whose result file exists is skipped (and
said so). A route whose run raises is reported with its error and counts as missing (0 in
DS/RC, a failure in SR), never silently dropped.

From Python (model agents of later issues): `evaluate_agent(agent_factory, routes,
out_dir, workers)` with a zero-argument factory returning an `Agent`.
"""

from __future__ import annotations

import json
import multiprocessing
import sys
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from deepsight.metrics.bench2drive import (
    Bench2DriveMetrics,
    Results,
    compute_metrics,
    format_table,
    load_results,
    merge_records,
)
from deepsight.sim.agents import Agent
from deepsight.sim.records import result_path, route_id, write_route
from deepsight.sim.routes import RouteSpec
from deepsight.sim.world import World, WorldConfig

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"


class EvaluationError(RuntimeError):
    """The evaluation could not produce scores (e.g. every route failed)."""


@dataclass
class RouteRun:
    """What one route's run produced (plain data: it crosses processes)."""

    route: RouteSpec
    status: str = ""
    driving_score: float = 0.0
    steps: int = 0
    seconds: float = 0.0
    error: str = ""


def drive(agent: Agent, route: RouteSpec, world: World, max_steps: int | None = None) -> tuple[dict, int]:
    """Drive `agent` over `route` in `world` until a criterion ends it (or `max_steps`):
    (the route's Bench2Drive record, steps driven)."""
    obs = world.reset(route, render=sorted(agent.sensors))
    agent.reset(route, world.geometry)
    steps = 0
    while not world.done:
        if max_steps is not None and steps >= max_steps:
            world.finish("Failed")
            break
        obs = world.step(agent.act(obs))
        steps += 1
    return world.record(), steps


def run_route(agent: Agent, route: RouteSpec, world: World, out_dir: str | Path,
              max_steps: int | None = None) -> RouteRun:
    """`drive`, then write the route's result and metric_info files under `out_dir`."""
    t0 = time.perf_counter()
    record, steps = drive(agent, route, world, max_steps)
    write_route(out_dir, route, record, world.metric_info())
    return RouteRun(route, record["status"], float(record["scores"]["score_composed"]), steps,
                    time.perf_counter() - t0)


# The worker processes inherit these (fork) or receive them once (spawn initializer).
_WORKER: dict[str, Any] = {}


def _init_worker(factory: Callable[[], Agent] | None, world_cfg: WorldConfig, sensors_cfg: dict | None,
                 out_dir: str, max_steps: int | None) -> None:
    if factory is not None:
        _WORKER["factory"] = factory
    _WORKER.update(world_cfg=world_cfg, sensors_cfg=sensors_cfg, out_dir=out_dir, max_steps=max_steps)


def _make_world(agent: Agent) -> World:
    sensors = None
    if agent.sensors:
        from deepsight.sim.sensors import SensorConfig, SensorSuite

        sensors = SensorSuite(SensorConfig.from_dict(_WORKER["sensors_cfg"] or {}))
    return World(_WORKER["world_cfg"], sensors=sensors)


def _run_one(route: RouteSpec) -> RouteRun:
    try:
        agent = _WORKER["factory"]()
        return run_route(agent, route, _make_world(agent), _WORKER["out_dir"], _WORKER["max_steps"])
    except Exception as e:  # reported per route by the parent, never dropped
        return RouteRun(route, error=f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=6)}")


def pending_routes(routes: list[RouteSpec], out_dir: str | Path) -> tuple[list[RouteSpec], list[RouteSpec]]:
    """(routes still to run, routes whose result file already exists)."""
    todo, done = [], []
    for r in routes:
        (done if result_path(out_dir, r).is_file() else todo).append(r)
    return todo, done


def evaluate_agent(
    agent_factory: Callable[[], Agent],
    routes: list[RouteSpec],
    out_dir: str | Path,
    workers: int = 2,
    world_cfg: WorldConfig | None = None,
    sensors_cfg: dict | None = None,
    max_steps: int | None = None,
    progress: bool = True,
    title: str = "",
) -> Bench2DriveMetrics:
    """Run `agent_factory()` closed-loop over `routes` and score them (see module doc).

    With workers > 1 the factory must survive the process start: any callable under the
    'fork' start method (Linux), a picklable one under 'spawn'.
    """
    if not routes:
        raise EvaluationError("no routes to evaluate")
    ids = [r.id for r in routes]
    if len(set(ids)) != len(ids):
        raise EvaluationError("route ids are not unique")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    world_cfg = world_cfg or WorldConfig()
    todo, done = pending_routes(routes, out)
    if done:
        print(f"evaluate: {len(done)} of {len(routes)} routes already have results in {out / 'results'}: "
              f"skipped ({', '.join(route_id(r) for r in done[:8])}{' ...' if len(done) > 8 else ''})")
    runs: list[RouteRun] = []
    if todo:
        bar = tqdm(total=len(todo), desc="routes", unit="route", disable=not progress, file=sys.stderr)
        if workers <= 1 or len(todo) == 1:
            _init_worker(agent_factory, world_cfg, sensors_cfg, str(out), max_steps)
            for r in todo:
                runs.append(_run_one(r))
                bar.update(1)
        else:
            method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
            ctx = multiprocessing.get_context(method)
            if method == "fork":
                _WORKER["factory"] = agent_factory  # inherited: any callable works
                init_args = (None, world_cfg, sensors_cfg, str(out), max_steps)
            else:
                init_args = (agent_factory, world_cfg, sensors_cfg, str(out), max_steps)
            with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=ctx,
                                     initializer=_init_worker, initargs=init_args) as pool:
                futures = [pool.submit(_run_one, r) for r in todo]
                for fut in as_completed(futures):
                    runs.append(fut.result())
                    bar.update(1)
        bar.close()
    failed = [r for r in runs if r.error]
    if failed:
        print(f"evaluate: {len(failed)} route(s) failed and count as missing:", file=sys.stderr)
        for r in failed:
            print(f"  {route_id(r.route)} ({r.route.scenario}): {r.error.splitlines()[0]}", file=sys.stderr)
        (out / "failures.json").write_text(json.dumps(
            [{"route_id": route_id(r.route), "scenario": r.route.scenario, "error": r.error} for r in failed], indent=2))
    return score(routes, out, title=title)


def score(routes: list[RouteSpec], out_dir: str | Path, title: str = "") -> Bench2DriveMetrics:
    """Merge the route results in `out_dir`, score them, write merged.json and metrics.json."""
    out = Path(out_dir)
    wanted = {route_id(r) for r in routes}
    files = [result_path(out, r) for r in routes if result_path(out, r).is_file()]
    if not files:
        raise EvaluationError(f"{out}: no route produced a result")
    records = []
    for f in files:
        records += load_results(f).records
    extra = sorted(p.stem for p in (out / "results").glob("*.json") if p.stem not in wanted)
    merged = merge_records(records, expected_routes=len(routes))
    (out / "merged.json").write_text(json.dumps(merged, indent=2))
    # score exactly the requested routes (a results folder may hold others from a larger set)
    results = Results(records, [str(f) for f in files])
    metrics = compute_metrics(results, expected_routes=len(routes), metric_dir=out / "metric")
    if extra:
        metrics.notes.append(f"{len(extra)} result files in {out / 'results'} are not in this route set and were not scored: {extra[:5]}")
    (out / "metrics.json").write_text(json.dumps(metrics.to_dict(), indent=2))
    print(format_table(metrics, title=title or f"Bench2Drive metrics ({out})"))
    return metrics


def agent_factory_from_config(agent_cfg: Any) -> Callable[[], Agent]:
    """A picklable factory for an agent config with `_target_` (conf/agent/*.yaml)."""
    from functools import partial

    from omegaconf import OmegaConf

    plain = OmegaConf.to_container(agent_cfg, resolve=True) if not isinstance(agent_cfg, dict) else dict(agent_cfg)
    if "_target_" not in plain:
        raise ValueError(f"agent config needs a _target_ (the agent class), got keys {sorted(plain)}")
    return partial(_instantiate, plain)


def _instantiate(plain: dict) -> Agent:
    from hydra.utils import instantiate

    agent = instantiate(plain)
    missing = [m for m in ("name", "sensors", "reset", "act") if not hasattr(agent, m)]
    if missing:
        raise TypeError(f"{plain['_target_']} is not an Agent: it lacks {missing}")
    return agent


def main(cfg: Any) -> Bench2DriveMetrics:
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    from deepsight.sim.routes import load_routes

    routes = load_routes(cfg.routes)
    out = cfg.out or HydraConfig.get().runtime.output_dir
    world_cfg = WorldConfig.from_dict(OmegaConf.to_container(cfg.sim, resolve=True), where="conf/sim")
    sensors_cfg = OmegaConf.to_container(cfg.sensors, resolve=True) if cfg.get("sensors") is not None else None
    agent_name = HydraConfig.get().runtime.choices.get("agent", "agent")
    routes_name = HydraConfig.get().runtime.choices.get("routes", "routes")
    print(f"evaluate: agent={agent_name} routes={routes_name} ({len(routes)}) workers={cfg.workers} -> {out}")
    t0 = time.perf_counter()
    metrics = evaluate_agent(agent_factory_from_config(cfg.agent), routes, out, workers=int(cfg.workers),
                             world_cfg=world_cfg, sensors_cfg=sensors_cfg, max_steps=cfg.max_steps,
                             title=f"Bench2Drive metrics: agent={agent_name} routes={routes_name}")
    print(f"evaluate: {len(routes)} routes in {time.perf_counter() - t0:.1f} s wall -> {out}")
    return metrics


def _entry() -> None:
    import hydra

    hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="evaluate")(main)()


if __name__ == "__main__":
    _entry()
