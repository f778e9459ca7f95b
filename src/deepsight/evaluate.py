"""Closed-loop evaluation in the embedded world, scored exactly as Bench2Drive scores.

    python -m deepsight.evaluate agent=expert routes=dev10 [workers=2] [out=DIR] [video=worst|all|none]
    python -m deepsight.evaluate agent=deepsight agent.run=runs/train/full/seed0 routes=eval

Runs every route of the set (a process pool of `workers`, tqdm progress), writing what a
Bench2Drive evaluation writes into `out` (default: the Hydra run dir,
runs/evaluate/<time>/):

    results/RouteScenario_<id>_rep0.json     {"_checkpoint": {"records": [record]}}
    metric/<save_name>/metric_info.json      the per-step comfort log
    metric/<save_name>/trace.jsonl           per step: ego pose, applied control, new infractions
    metric/<save_name>/route.json            the route (scenario, seed, weather) for replays
    metric/<save_name>/predictions.jsonl     model agents: per replan the plan, CoT, latency
    metric/<save_name>/agent.json            model agents: replans, decode failures, CoT count
    merged.json                              `merge_records` of all records
    metrics.json                             every figure (`Bench2DriveMetrics.to_dict`)
    failures.json                            routes that raised, with their errors (if any)

The folder's evaluate.json records who drove (agent config, checkpoint size/mtime, routes,
sim settings); resuming a folder driven by anything else is refused. Then prints
`format_table` (and, for model agents, decode failures, CoT trigger rate and
latency per replan, also under "agent" in metrics.json) and writes MP4 replays of the
three worst routes into videos/ (`video=worst|all|none`, `deepsight.sim.replay`). Resumable: a route whose result file exists is skipped (and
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
from collections.abc import Callable, Collection
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from deepsight.atomic import write_json_atomic, write_text_atomic
from deepsight.cache import stable_hash
from deepsight.config import from_dict
from deepsight.metrics.bench2drive import (
    Bench2DriveMetrics,
    Results,
    compute_metrics,
    format_table,
    load_results,
    merge_records,
)
from deepsight.sim.agents import Agent
from deepsight.sim.records import metric_info_path, result_path, route_id, write_route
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
    agent_stats: dict | None = None  # what a model agent's finish() reported (agent.json)


def drive(agent: Agent, route: RouteSpec, world: World, max_steps: int | None = None) -> tuple[dict, int, list[dict]]:
    """Drive `agent` over `route` in `world` until a criterion ends it (or `max_steps`):
    (the route's Bench2Drive record, steps driven, the per-step trace).

    The trace has one entry per step: the ego pose and speed the agent saw, the control
    the world applied in response and the infraction messages that step added. The world
    is deterministic, so re-applying the controls reproduces the drive (`deepsight.sim.replay`).
    """
    obs = world.reset(route, render=sorted(agent.sensors))
    agent.reset(route, world.geometry)
    steps, trace = 0, []
    seen = {k: 0 for k in world.monitor.events}
    while not world.done:
        if max_steps is not None and steps >= max_steps:
            world.finish("Failed")
            break
        ego = obs.ego
        obs = world.step(agent.act(obs))
        c = world.control
        new = []
        for k, msgs in world.monitor.events.items():
            new += [{"key": k, "message": m} for m in msgs[seen[k]:]]
            seen[k] = len(msgs)
        trace.append({"frame": steps, "t": round(steps * world.cfg.dt, 3), "x": round(ego.x, 4),
                      "y": round(ego.y, 4), "yaw": round(ego.yaw, 5), "speed": round(ego.speed, 3),
                      "throttle": c.throttle, "steer": c.steer, "brake": c.brake, "infractions": new})
        steps += 1
    return world.record(), steps, trace


def trace_path(out_dir: str | Path, route: RouteSpec) -> Path:
    """`metric/<save_name>/trace.jsonl`: one line per step (`drive`)."""
    return metric_info_path(out_dir, route).with_name("trace.jsonl")


def predictions_path(out_dir: str | Path, route: RouteSpec) -> Path:
    """`metric/<save_name>/predictions.jsonl`: one line per replan of a model agent."""
    return metric_info_path(out_dir, route).with_name("predictions.jsonl")


def write_jsonl(path: Path, rows: list[dict]) -> None:
    write_text_atomic(path, "".join(json.dumps(r, separators=(",", ":")) + "\n" for r in rows))


DRIVEN_BY = "driven_by.json"  # per route, beside trace.jsonl: the identity hash of what drove it


def run_route(agent: Agent, route: RouteSpec, world: World, out_dir: str | Path,
              max_steps: int | None = None, identity: str | None = None) -> RouteRun:
    """`drive`, then write the route's files under `out_dir`: trace.jsonl, the agent's
    predictions.jsonl and agent.json (agents with `finish()`), driven_by.json (`identity`,
    the hash of `evaluation_identity`), metric_info and, last, the result (its presence
    marks the route finished)."""
    t0 = time.perf_counter()
    record, steps, trace = drive(agent, route, world, max_steps)
    write_jsonl(trace_path(out_dir, route), trace)
    write_json_atomic(trace_path(out_dir, route).with_name("route.json"), asdict(route))
    if identity is not None:
        write_json_atomic(trace_path(out_dir, route).with_name(DRIVEN_BY), {"identity": identity})
    stats = None
    finish = getattr(agent, "finish", None)
    if callable(finish):  # a model agent: its per-replan log and counters
        report = finish()
        write_jsonl(predictions_path(out_dir, route), report.pop("predictions", []))
        stats = report
        write_json_atomic(predictions_path(out_dir, route).with_name("agent.json"), report)
    write_route(out_dir, route, record, world.metric_info())
    return RouteRun(route, record["status"], float(record["scores"]["score_composed"]), steps,
                    time.perf_counter() - t0, agent_stats=stats)


# The worker processes inherit these (fork) or receive them once (spawn initializer).
_WORKER: dict[str, Any] = {}


def _init_worker(factory: Callable[[], Agent] | None, world_cfg: WorldConfig, sensors_cfg: dict | None,
                 out_dir: str, max_steps: int | None, identity: str | None = None) -> None:
    if factory is not None:
        _WORKER["factory"] = factory
    _WORKER.update(world_cfg=world_cfg, sensors_cfg=sensors_cfg, out_dir=out_dir, max_steps=max_steps,
                   identity=identity)


def _make_world(agent: Agent) -> World:
    sensors = None
    if agent.sensors:
        from deepsight.sim.sensors import SensorConfig, SensorSuite

        sensors = SensorSuite(from_dict(SensorConfig, _WORKER["sensors_cfg"] or {}, "sensors"))
    return World(_WORKER["world_cfg"], sensors=sensors)


def _run_one(route: RouteSpec) -> RouteRun:
    try:
        if "agent" not in _WORKER:  # once per worker process: a model agent loads its run once
            _WORKER["agent"] = _WORKER["factory"]()
        agent = _WORKER["agent"]
        return run_route(agent, route, _make_world(agent), _WORKER["out_dir"], _WORKER["max_steps"],
                         _WORKER.get("identity"))
    except Exception as e:  # reported per route by the parent, never dropped
        return RouteRun(route, error=f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=6)}")


def pending_routes(routes: list[RouteSpec], out_dir: str | Path,
                   identity: str | None = None, accepted: Collection[str] = ()) -> tuple[list[RouteSpec], list[RouteSpec]]:
    """(routes still to run, routes whose result file already exists). With `identity`, a
    finished route that records another driver (driven_by.json: neither `identity` nor one
    of `accepted`) is refused, naming it; a route without the file (written before it
    existed) is taken on the folder's evaluate.json. Records under an accepted former hash
    are rewritten to `identity` once nothing is refused, so the folder stays resumable after
    evaluate.json moves on to another route list."""
    todo, done, other, former = [], [], [], []
    for r in routes:
        if not result_path(out_dir, r).is_file():
            todo.append(r)
            continue
        done.append(r)
        f = trace_path(out_dir, r).with_name(DRIVEN_BY)
        if identity is not None and f.is_file():
            try:
                recorded = json.loads(f.read_text()).get("identity")
            except (OSError, ValueError, AttributeError) as e:
                raise EvaluationError(f"{f}: unreadable ({e}); who drove this route is unknown: give another "
                                      "out=DIR (or remove the route's files)") from e
            if recorded != identity:
                (former if recorded in accepted else other).append(f)
    if other:
        raise EvaluationError(f"{len(other)} finished route(s) in {out_dir} were driven by something else than this "
                              f"evaluation ({', '.join(str(f) for f in other[:3])}{' ...' if len(other) > 3 else ''}); "
                              "resuming would mix results: give another out=DIR (or remove them)")
    for f in former:
        write_json_atomic(f, {"identity": identity})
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
    identity: str | None = None,
    accepted: Collection[str] = (),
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
    todo, done = pending_routes(routes, out, identity, accepted)
    if done:
        print(f"evaluate: {len(done)} of {len(routes)} routes already have results in {out / 'results'}: "
              f"skipped ({', '.join(route_id(r) for r in done[:8])}{' ...' if len(done) > 8 else ''})")
    runs: list[RouteRun] = []
    if todo:
        bar = tqdm(total=len(todo), desc="routes", unit="route", disable=not progress, file=sys.stderr)
        if workers <= 1 or len(todo) == 1:
            _WORKER.clear()
            _init_worker(agent_factory, world_cfg, sensors_cfg, str(out), max_steps, identity)
            for r in todo:
                runs.append(_run_one(r))
                bar.update(1)
        else:
            method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
            ctx = multiprocessing.get_context(method)
            _WORKER.clear()
            if method == "fork":
                _WORKER["factory"] = agent_factory  # inherited: any callable works
                init_args = (None, world_cfg, sensors_cfg, str(out), max_steps, identity)
            else:
                init_args = (agent_factory, world_cfg, sensors_cfg, str(out), max_steps, identity)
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
    body = metrics.to_dict()
    agent = agent_summary(routes, out)
    if agent is not None:
        body["agent"] = agent
    (out / "metrics.json").write_text(json.dumps(body, indent=2))
    print(format_table(metrics, title=title or f"Bench2Drive metrics ({out})"))
    if agent is not None:
        print(format_agent(agent))
    return metrics


def agent_summary(routes: list[RouteSpec], out_dir: str | Path) -> dict | None:
    """A model agent's figures over the routes (from each route's agent.json and
    predictions.jsonl): replans, decode failures by reason, CoT trigger rate, latency per
    replan (mean, p95). None when no route has an agent.json (privileged agents)."""
    reports, latencies = [], []
    for r in routes:
        f = predictions_path(out_dir, r).with_name("agent.json")
        if f.is_file() and result_path(out_dir, r).is_file():
            reports.append(json.loads(f.read_text()))
            with predictions_path(out_dir, r).open() as fh:
                latencies += [json.loads(line)["latency_s"] for line in fh if line.strip()]
    if not reports:
        return None
    import numpy as np

    replans = sum(int(x["replans"]) for x in reports)
    failures: dict[str, int] = {}
    for x in reports:
        for reason, n in x.get("decode_failures", {}).items():
            failures[reason] = failures.get(reason, 0) + int(n)
    cot = sum(int(x.get("cot_fired", 0)) for x in reports)
    held = sum(int(x.get("hazard_held", 0)) for x in reports)  # agent.hazard_brake's stops
    creeps = sum(int(x.get("creeps", 0)) for x in reports)  # agent.creep's unblockings
    crept = sum(int(x.get("crept", 0)) for x in reports)
    lat = np.asarray(latencies, float)
    return {
        "routes": len(reports),
        "replans": replans,
        "decode_failures": sum(failures.values()),
        "decode_failure_reasons": failures,
        "decode_fallback": reports[0].get("fallback", ""),
        "cot_fired": cot,
        "cot_trigger_rate": cot / replans if replans else None,
        "hazard_held": held,
        "creeps": creeps,
        "crept": crept,
        "latency_s": {"mean": float(lat.mean()) if len(lat) else None,
                      "p95": float(np.percentile(lat, 95)) if len(lat) else None, "n": int(len(lat))},
        "latency_parts_s": _mean_parts(reports),
    }


def _mean_parts(reports: list[dict]) -> dict[str, float]:
    """Replan-weighted mean of each latency part (vision, prefill, decode, ...)."""
    tot: dict[str, float] = {}
    n = sum(int(x["replans"]) for x in reports) or 1
    for x in reports:
        for k, v in x.get("latency_parts_s", {}).items():
            tot[k] = tot.get(k, 0.0) + float(v) * int(x["replans"])
    return {k: v / n for k, v in tot.items()}


def format_agent(a: dict) -> str:
    lat = a["latency_s"]
    rate = a["cot_trigger_rate"]
    lines = [f"agent: {a['replans']} replans over {a['routes']} routes; "
             f"decode failures {a['decode_failures']} ({a['decode_fallback']}); "
             f"CoT trigger rate {'n/a' if rate is None else f'{100 * rate:.1f} %'} ({a['cot_fired']})"]
    if lat["mean"] is not None:  # agents that time their replans
        lines.append(f"  latency per replan: mean {lat['mean']:.3f} s, p95 {lat['p95']:.3f} s"
                     + ("  (" + ", ".join(f"{k} {v:.3f}" for k, v in a["latency_parts_s"].items()) + ")"
                        if a["latency_parts_s"] else ""))
    if a.get("hazard_held"):
        lines.append(f"  held at rest by the hazard brake: {a['hazard_held']} replans "
                     f"({100 * a['hazard_held'] / max(a['replans'], 1):.1f} %)")
    if a.get("creeps"):
        lines.append(f"  crept forward after a standstill: {a['creeps']} times, {a['crept']} replans "
                     f"({100 * a['crept'] / max(a['replans'], 1):.1f} %)")
    for reason, n in sorted(a["decode_failure_reasons"].items(), key=lambda kv: -kv[1]):
        lines.append(f"  decode failure x{n}: {reason}")
    return "\n".join(lines)


IDENTITY_FILE = "evaluate.json"


def checkpoint_stamp(agent_cfg: Any) -> dict | None:
    """Size and mtime of a model agent's checkpoint: a retrained run at the same path differs."""
    run = agent_cfg.get("run") if hasattr(agent_cfg, "get") else None
    if not run:
        return None
    p = Path(str(run))
    ckpt = p if p.is_file() else p / "checkpoints" / f"{agent_cfg.get('checkpoint', 'last')}.ckpt"
    return {"path": str(ckpt), "size": ckpt.stat().st_size, "mtime": ckpt.stat().st_mtime} if ckpt.is_file() else None


def driver_identity(identity: dict) -> dict:
    """An `evaluation_identity` without its route list: what one route's record depends on
    (a route drives the same whichever other routes share the folder)."""
    return {k: v for k, v in identity.items() if k != "routes"}


def check_identity(out_dir: str | Path, identity: dict) -> set[str]:
    """Record what drives into `out_dir` (evaluate.json); refuse to resume a folder whose
    routes were driven by another agent, run or sim config. Another route list is resumed
    (32 routes, then all 80, drive only the 48 new ones). Returns the route hashes
    (driven_by.json) that count as this driver's: the driver identity's, and the folder's
    former full identity's (route records written before routes left the hash)."""
    out = Path(out_dir)
    f = out / IDENTITY_FILE
    accepted = {identity_hash(driver_identity(identity))}
    if f.is_file():
        try:
            before = json.loads(f.read_text())
        except (OSError, ValueError) as e:
            raise EvaluationError(f"{f}: unreadable ({e}); who drove this folder is unknown: give another out=DIR") from e
        diff = sorted(k for k in set(before) | set(identity) if k != "routes" and before.get(k) != identity.get(k))
        if diff:
            raise EvaluationError(f"{f}: this folder was evaluated with a different {diff}; resuming would mix "
                                  "results: give another out=DIR (or remove the folder)")
        accepted.add(identity_hash(before))
    elif out.is_dir() and any((out / "results").glob("*.json")):
        raise EvaluationError(f"{out}: holds route results but no {IDENTITY_FILE} (who drove them is unknown): "
                              "give another out=DIR")
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(f, identity)
    return accepted


def plain_config(agent_cfg: Any) -> dict:
    """An agent config (DictConfig or dict) as a plain, resolved dict."""
    from omegaconf import OmegaConf

    return OmegaConf.to_container(agent_cfg, resolve=True) if not isinstance(agent_cfg, dict) else dict(agent_cfg)


def agent_factory_from_config(agent_cfg: Any) -> Callable[[], Agent]:
    """A picklable factory for an agent config with `_target_` (conf/agent/*.yaml)."""
    from functools import partial

    plain = plain_config(agent_cfg)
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


def selected_routes(cfg: Any) -> list[RouteSpec]:
    """The route set's routes, or its first `max_routes` (a smoke run's two)."""
    from deepsight.sim.routes import load_routes

    routes = load_routes(cfg.routes)
    n = cfg.get("max_routes")
    if n is not None:
        if int(n) < 1:
            raise ValueError(f"max_routes must be >= 1 (or null: every route), got {n}")
        routes = routes[: int(n)]
    return routes


def evaluation_identity(cfg: Any, agent_name: str, routes: list[RouteSpec] | None = None) -> dict:
    """What drives an evaluation, recorded in its folder (evaluate.json) and compared before
    a folder is resumed or a sweep reuses its figures: the agent config and name, the
    checkpoint it loads, the route list, the sim settings and the step cap. Not the worker
    count or the videos: those do not change a route's record."""
    from omegaconf import OmegaConf

    routes = selected_routes(cfg) if routes is None else routes
    return {"agent": resolved_agent_config(cfg.agent), "agent_name": agent_name,
            "routes": [route_id(r) for r in routes], "sim": OmegaConf.to_container(cfg.sim, resolve=True),
            "max_steps": cfg.max_steps, "checkpoint": checkpoint_stamp(cfg.agent)}


def resolved_agent_config(agent_cfg: Any) -> dict:
    """The agent config as it drives: the agent class's `resolved_config` (where it has one)
    turns defaults that depend on the run, e.g. DeepSightAgent's speed=auto, into what they
    resolve to, so that an evaluation's identity changes when what drives does."""
    from hydra.utils import get_class

    plain = plain_config(agent_cfg)
    resolve = getattr(get_class(plain["_target_"]), "resolved_config", None) if "_target_" in plain else None
    return resolve(plain) if resolve is not None else plain


def identity_hash(identity: dict) -> str:
    """12 hex digits of an `evaluation_identity` (route records and sweep entries keep it)."""
    return stable_hash(identity, 12)


def run_evaluation(cfg: Any, out: str | Path, agent_name: str, routes_name: str) -> Bench2DriveMetrics:
    """Evaluate a composed conf/evaluate.yaml config into `out` (the CLI and the sweep
    job, `deepsight.sweep`, both come here): refuse a folder driven by anything else,
    drive the pending routes, score, write the replays `cfg.video` asks for."""
    from omegaconf import OmegaConf

    routes = selected_routes(cfg)
    world_cfg = from_dict(WorldConfig, OmegaConf.to_container(cfg.sim, resolve=True), "conf/sim")
    sensors_cfg = OmegaConf.to_container(cfg.sensors, resolve=True) if cfg.get("sensors") is not None else None
    print(f"evaluate: agent={agent_name} routes={routes_name} ({len(routes)}) workers={cfg.workers} -> {out}")
    identity = evaluation_identity(cfg, agent_name, routes)
    accepted = check_identity(out, identity)
    t0 = time.perf_counter()
    metrics = evaluate_agent(agent_factory_from_config(cfg.agent), routes, out, workers=int(cfg.workers),
                             world_cfg=world_cfg, sensors_cfg=sensors_cfg, max_steps=cfg.max_steps,
                             title=f"Bench2Drive metrics: agent={agent_name} routes={routes_name}",
                             identity=identity_hash(driver_identity(identity)), accepted=accepted)
    print(f"evaluate: {len(routes)} routes in {time.perf_counter() - t0:.1f} s wall -> {out}")
    if cfg.video != "none":
        from deepsight.sim.replay import render_videos

        videos = render_videos(out, cfg.video, k=3, world_cfg=world_cfg, sensors_cfg=sensors_cfg)
        for v in videos:
            print(f"evaluate: video {v.path} ({v.frames} frames"
                  + (f", replay diverged at step {v.diverged_at})" if v.diverged_at is not None else ")"))
    return metrics


def main(cfg: Any) -> Bench2DriveMetrics:
    from hydra.core.hydra_config import HydraConfig

    hc = HydraConfig.get()
    return run_evaluation(cfg, cfg.out or hc.runtime.output_dir, hc.runtime.choices.get("agent", "agent"),
                          hc.runtime.choices.get("routes", "routes"))


def _entry() -> None:
    import hydra

    hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="evaluate")(main)()


if __name__ == "__main__":
    _entry()
