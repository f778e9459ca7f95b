"""Collect training clips: the expert drives each route of a route set with all sensors.

    python -m deepsight.sim.collect [routes=train] [out=data/clips/embedded] [workers=2] [max_routes=N]

    python -m deepsight.sim.collect ... noise.enabled=true        # DART: perturbed control, expert labels
    python -m deepsight.sim.collect ... driver=runs/train/full/seed0 # DAgger: a trained run drives
                                                                     # (gate.*: expert takeovers;
                                                                     # +driver_args.speed=head: its agent's arguments)

One clip per route, `<Scenario>_Embedded_Route<id>_Weather<w>`, in Bench2Drive's layout
(`clip_writer`). Routes run in a process pool (`workers`); a finished clip is skipped and
counted, so an interrupted collection resumes where it stopped, but only when its
meta.json says it was made the same way (driver, its agent and arguments, DART noise,
DAgger gate): a clip made
otherwise is a failed route naming the difference, and is kept as it is. A route that fails is
reported with its error (its unfinished clip is removed), never dropped silently. The
summary (written / skipped / failed with reasons, frames, disk size, per scenario; for
DAgger roll-outs, the learner's share of the steps, the expert's takeovers by trigger and the
roll-outs that ended stuck) is printed and written to `<out>/collect_summary.json`; every
collection into a folder also appends its summary, stamped, to `<out>/collect_history.jsonl`,
so a later round (or a collection beside it) into the same folder does not erase the record
of an earlier one.

From Python (e.g. training, when clips are missing): `collect(cfg_or_args)` with a
composed `conf/collect.yaml`, a mapping of overrides (`{"routes": "train", "workers": 2}`)
or a list of override strings, or `collect_clips(routes=..., out=..., workers=...)`; both
return a `CollectSummary`.

Frame t of a clip holds the observation at step t, the sensor images rendered from it,
the expert's decision at t and the control the world applied in response (the world
reports it in the next observation's `dynamics`); the terminal observation, which no
action follows, is not written.
"""

from __future__ import annotations

import json
import multiprocessing
import sys
import time
import traceback
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from tqdm import tqdm

import deepsight.sim.world  # noqa: F401  (registers the sim group's schema, which conf/collect.yaml composes)
from deepsight.config import CONF_DIR, compose, from_dict
from deepsight.sim.clip_writer import ClipInfo, ClipWriter, clip_name, is_complete
from deepsight.sim.sensors import SensorConfig, SensorSuite
from deepsight.sim.state import Control
from deepsight.sim.weather import make_weather

SUMMARY_FILE = "collect_summary.json"  # the latest collection into the folder
HISTORY_FILE = "collect_history.jsonl"  # every collection into it, one line each


DEFAULT_DRIVER_AGENT = "deepsight.drive.DeepSightAgent"  # what drove DAgger clips whose meta.json names none


@dataclass
class RouteTask:
    """Everything a worker needs for one route (plain data: it crosses processes)."""

    route: Any  # deepsight.sim.routes.RouteSpec
    out: str
    world: dict
    sensors: dict
    jpeg_quality: int = 85
    png_compression: int = 1
    max_steps: int | None = None
    noise: dict | None = None  # deepsight.sim.noise.NoiseConfig (DART-style perturbations)
    driver: str | None = None  # a trained run that drives instead of the expert (DAgger)
    gate: dict | None = None  # deepsight.sim.dagger.GateConfig: when the expert takes over from the driver
    # the agent class that loads and drives `driver`, instantiated by name so that the
    # simulator never imports the model stack (conf/collect.yaml `driver_agent`)
    driver_agent: str = DEFAULT_DRIVER_AGENT
    driver_args: dict = field(default_factory=dict)  # its keyword arguments, e.g. {"speed": "head"}


@dataclass
class RouteResult:
    route_id: int
    scenario: str
    name: str
    status: str  # written | skipped | failed
    frames: int = 0
    bytes: int = 0
    seconds: float = 0.0
    error: str = ""
    expert_status: str = ""  # the expert's Bench2Drive status on the route ("" if not finished)
    expert_success: bool | None = None
    noise_steps: int = 0  # frames whose executed control was perturbed (collect noise)
    gate: dict | None = None  # a DAgger roll-out's GateStats (who drove, takeovers by trigger)


@dataclass
class CollectSummary:
    """What a collection did; `failed` lists every failed route with its error."""

    out: str
    routes: int
    written: int
    skipped: int
    failed: list[dict[str, Any]]
    frames_written: int
    frames_skipped: int
    bytes_written: int
    bytes_total: int  # every clip of this route set in `out`
    seconds: float
    per_scenario: dict[str, dict[str, int]]
    expert_not_clean: list[str] = field(default_factory=list)  # clips whose expert run was no success
    # the DAgger roll-outs written by this call (`dagger_summary`); None without a driver
    dagger: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def frame_ranges(frames: Sequence[int]) -> list[list[int]]:
    """Sorted frame numbers -> [[first, last], ...] runs: [1, 2, 3, 7] -> [[1, 3], [7, 7]]."""
    out: list[list[int]] = []
    for f in frames:
        if out and f == out[-1][1] + 1:
            out[-1][1] = f
        else:
            out.append([f, f])
    return out


def check_driver_args(driver_agent: str, driver_args: Mapping[str, Any]) -> None:
    """A misspelt driver argument is an error before any route runs (not one failed route
    per route, each after loading the run); its values: `check_driver`."""
    import inspect

    from hydra.utils import get_class

    params = inspect.signature(get_class(driver_agent)).parameters
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        return
    takes = [n for n in params if n not in ("self", "run", "threads")]  # run and threads: set by collect
    for key in driver_args:
        if key not in takes:
            raise ValueError(f"driver_args.{key}: {driver_agent} takes no argument {key!r} (it takes {takes})")


def check_driver(driver: str, driver_agent: str, driver_args: Mapping[str, Any]) -> None:
    """Load the driver once, as each route will, so that a bad run or argument value (e.g.
    speed=fast, or speed=head for a run without the head) is one error before any route
    runs, naming the driver and its arguments (their names: `check_driver_args`, first)."""
    import torch
    from hydra.utils import instantiate

    threads = torch.get_num_threads()  # the agent sets its own; this process keeps the caller's
    try:
        instantiate({"_target_": driver_agent, "run": driver, "threads": 1, **driver_args})
    except Exception as e:  # hydra wraps the agent's own error; keep its words
        cause = e.__cause__ or e
        raise ValueError(f"driver={driver} ({driver_agent}, driver_args={dict(driver_args)}): {cause}") from e
    finally:
        torch.set_num_threads(threads)


def task_provenance(driver: Any, noise: Mapping[str, Any] | None, gate: Mapping[str, Any] | None,
                    driver_agent: str = DEFAULT_DRIVER_AGENT,
                    driver_args: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """What makes a clip's frames: who drives (a run, through which agent class with which
    arguments, or the expert), the DART noise (when on) and the DAgger gate (with a
    driver); JSON-normalised, to compare with a clip's."""
    from deepsight.sim.dagger import GateConfig
    from deepsight.sim.noise import NoiseConfig

    n = asdict(NoiseConfig.from_dict(noise))
    out = {"driver": str(driver) if driver else None, "driver_agent": driver_agent if driver else None,
           "driver_args": dict(driver_args or {}) if driver else None, "noise": n if n["enabled"] else None,
           "gate": asdict(GateConfig.from_dict(gate)) if driver else None}
    return json.loads(json.dumps(out))


def clip_provenance(meta: Mapping[str, Any]) -> dict[str, Any]:
    """`task_provenance` of a finished clip, from its meta.json."""
    from deepsight.sim.dagger import GateConfig
    from deepsight.sim.noise import NoiseConfig

    drv, noise = meta.get("driver") or {}, meta.get("noise")
    gate = drv.get("gate")
    out = {"driver": drv.get("run"), "driver_agent": drv.get("agent", DEFAULT_DRIVER_AGENT) if drv else None,
           "driver_args": drv.get("args", {}) if drv else None,  # clips older than driver_args: none
           "noise": {f.name: noise[f.name] for f in fields(NoiseConfig) if f.name in noise} if noise else None,
           "gate": {f.name: gate[f.name] for f in fields(GateConfig) if f.name in gate} if gate else None}
    return json.loads(json.dumps(out))


def dir_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in Path(path).rglob("*") if p.is_file())


# ---------------------------------------------------------------- one route


def collect_route(task: RouteTask) -> RouteResult:
    """Drive one route and write its clip (runs in a worker process): the expert drives
    (optionally with DART noise on its control), or, with `task.driver`, a trained run
    drives and the expert's plan at each visited state is the label (DAgger); the gate
    (`deepsight.sim.dagger`) hands the wheel to the expert for a while after the learner's
    infractions and stalls."""
    from deepsight.metrics.bench2drive import is_success
    from deepsight.sim.agents import ExpertAgent
    from deepsight.sim.dagger import ExpertGate, GateConfig
    from deepsight.sim.noise import DartNoise, NoiseConfig
    from deepsight.sim.world import World, WorldConfig

    r = task.route
    name = clip_name(r.scenario, r.id, r.weather, r.town)
    res = RouteResult(r.id, r.scenario, name, "failed")
    t0 = time.perf_counter()
    try:
        suite = SensorSuite(from_dict(SensorConfig, task.sensors, "sensors"))
        agent = ExpertAgent()
        driver = None
        if task.driver:  # DAgger: a trained run drives, the expert only labels
            from hydra.utils import instantiate

            driver = instantiate({"_target_": task.driver_agent, "run": task.driver, "threads": 1, **task.driver_args})
            world = World(from_dict(WorldConfig, task.world, "sim config"), sensors=SensorSuite(from_dict(SensorConfig, task.sensors, "sensors")))
            obs = world.reset(r, render=sorted(driver.sensors))
            driver.reset(r, world.geometry)
        else:
            world = World(from_dict(WorldConfig, task.world, "sim config"))
            obs = world.reset(r)
        agent.reset(r, world.geometry)
        weather = make_weather(r.weather)  # the look the world gives this route
        suite.reset(world.geometry, weather)
        info = ClipInfo(r.scenario, r.id, r.seed, r.weather, r.town)
        with ClipWriter(task.out, info, suite.calibration(), suite.cfg, weather,
                        task.jpeg_quality, task.png_compression) as writer:
            noise = DartNoise(NoiseConfig.from_dict(task.noise), r.seed, world.cfg.dt)
            gate = ExpertGate(GateConfig.from_dict(task.gate))
            expert_frames: list[int] = []
            while not world.done and (task.max_steps is None or writer.frames < task.max_steps) \
                    and not gate.stuck:
                action = agent.act(obs)  # the label: the expert's plan from the state we are in
                decision = agent.last_action
                images = suite.render(obs.snapshot, suite.names)
                if driver is not None:
                    learner = driver.act(obs)  # every step, so its live history stays whole
                    if gate.expert_drives(obs.t, obs.ego.speed, action.waypoints, world.monitor.events):
                        expert_frames.append(writer.frames)
                        nxt = world.step(action)
                    else:
                        nxt = world.step(learner)
                elif noise.cfg.enabled:  # execute a perturbed control; the label stays the plan
                    nxt = world.step(noise.perturb(world.follower.control(action, world.ego_speed), decision, obs.t))
                else:
                    nxt = world.step(action)
                d = nxt.dynamics  # the control the world applied in response to `obs`
                writer.add(obs, images, Control(d.throttle, d.steer, d.brake), decision, plan=action.waypoints)
                obs = nxt
            extra: dict[str, Any] = {"truncated": not world.done}
            if driver is not None:
                extra["driver"] = {"run": task.driver, "agent": task.driver_agent, "args": task.driver_args,
                                   "replans": len(driver.log),
                                   "decode_failures": sum(driver.failures.values()),
                                   "gate": {**asdict(gate.cfg), **gate.stats.to_dict(),
                                            "expert_frames": frame_ranges(expert_frames)}}
                res.gate = gate.stats.to_dict()
            if noise.cfg.enabled:
                extra["noise"] = {**asdict(noise.cfg), "episodes": noise.episodes,
                                  "steps_perturbed": noise.steps_perturbed}
                res.noise_steps = noise.steps_perturbed
            if world.done:
                record = world.record()
                # the clip's bytes must not depend on the machine: the record's wall time
                # stays out (it would change meta.json's size, so the data fingerprint)
                extra["record"] = {**record, "meta": {k: v for k, v in record["meta"].items()
                                                      if k != "duration_system"}}
                res.expert_status = str(record.get("status", ""))
                res.expert_success = bool(is_success(record))
            path = writer.finish(extra)
        res.status, res.frames, res.bytes = "written", writer.frames, dir_bytes(path)
    except Exception as e:  # reported in the summary with its error, never dropped
        tb = traceback.extract_tb(e.__traceback__)
        at = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
        res.error = f"{type(e).__name__}: {e}{at}"
    res.seconds = time.perf_counter() - t0
    return res


# ---------------------------------------------------------------- configuration


def _overrides(mapping: Mapping[str, Any], prefix: str = "") -> list[str]:
    out = []
    for k, v in mapping.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out += _overrides(v, key + ".")
        elif v is None:
            out.append(f"{key}=null")
        elif isinstance(v, Sequence) and not isinstance(v, str):
            out.append(f"{key}=[{','.join(str(x) for x in v)}]")
        else:
            out.append(f"{key}={v}")
    return out


def compose_config(overrides: Sequence[str] = ()) -> Any:
    """`conf/collect.yaml` with Hydra overrides (inside a running Hydra app too)."""
    return compose("collect", overrides)


def _as_config(cfg_or_args: Any) -> Any:
    from omegaconf import DictConfig

    if isinstance(cfg_or_args, DictConfig) and all(k in cfg_or_args for k in ("out", "sim", "sensors", "routes")):
        return cfg_or_args
    if cfg_or_args is None:
        return compose_config()
    if isinstance(cfg_or_args, Mapping):
        return compose_config(_overrides(cfg_or_args))
    if isinstance(cfg_or_args, Sequence) and not isinstance(cfg_or_args, str):
        return compose_config([str(a) for a in cfg_or_args])
    raise TypeError(f"collect() takes a collect config, a mapping of overrides or override strings, "
                    f"not {type(cfg_or_args).__name__}")


def _round_robin(routes: list) -> list:
    """Interleave scenario types (stable within a type), so the first N cover N types."""
    by_type: dict[str, list] = {}
    for r in routes:
        by_type.setdefault(r.scenario, []).append(r)
    out, queues = [], list(by_type.values())
    while any(queues):
        for q in queues:
            if q:
                out.append(q.pop(0))
    return out


# ---------------------------------------------------------------- the collection


def collect(cfg_or_args: Any = None) -> CollectSummary:
    """Collect the clips of a route set (see the module docstring)."""
    from omegaconf import OmegaConf

    from deepsight.sim.routes import load_routes

    cfg = _as_config(cfg_or_args)
    routes = _round_robin(load_routes(cfg.routes))
    if cfg.max_routes is not None:
        if int(cfg.max_routes) < 1:
            raise ValueError(f"max_routes must be >= 1, got {cfg.max_routes}")
        routes = routes[: int(cfg.max_routes)]
    workers = int(cfg.workers)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    out = Path(str(cfg.out))
    out.mkdir(parents=True, exist_ok=True)
    world_cfg = OmegaConf.to_container(cfg.sim, resolve=True)
    sensor_cfg = OmegaConf.to_container(cfg.sensors, resolve=True)
    from_dict(SensorConfig, sensor_cfg, "sensors")  # fail on a bad sensor config before any worker starts
    from deepsight.sim.noise import NoiseConfig

    noise = OmegaConf.to_container(cfg.noise, resolve=True) if cfg.get("noise") is not None else None
    NoiseConfig.from_dict(noise)  # and on a bad noise config
    from deepsight.sim.dagger import GateConfig

    gate = OmegaConf.to_container(cfg.gate, resolve=True) if cfg.get("gate") is not None else None
    GateConfig.from_dict(gate)  # and on a bad gate
    driver_agent = str(cfg.get("driver_agent") or DEFAULT_DRIVER_AGENT)
    driver_args = OmegaConf.to_container(cfg.driver_args, resolve=True) if cfg.get("driver_args") else {}
    if cfg.get("driver"):
        check_driver_args(driver_agent, driver_args)  # cheap, before the clips are read
    t0 = time.perf_counter()
    results: list[RouteResult] = []
    todo: list[RouteTask] = []
    for r in routes:
        name = clip_name(r.scenario, r.id, r.weather, r.town)
        if is_complete(out / name):
            meta = json.loads((out / name / "meta.json").read_text())
            made, want = clip_provenance(meta), task_provenance(cfg.get("driver"), noise, gate, driver_agent, driver_args)
            if made != want:  # never count a clip someone else drove as done; it is kept as it is
                diff = sorted(k for k in want if made[k] != want[k])
                results.append(RouteResult(
                    r.id, r.scenario, name, "failed", error=f"{out / name} exists but was collected with "
                    f"{ {k: made[k] for k in diff} }, not { {k: want[k] for k in diff} }: give another out= "
                    "or remove the clip"))
                continue
            results.append(RouteResult(r.id, r.scenario, name, "skipped", int(meta["frames"]), dir_bytes(out / name)))
        else:
            todo.append(RouteTask(r, str(out), world_cfg, sensor_cfg, int(cfg.jpeg_quality),
                                  int(cfg.png_compression), None if cfg.max_steps is None else int(cfg.max_steps),
                                  noise, str(cfg.driver) if cfg.get("driver") else None, gate, driver_agent,
                                  driver_args))
    if todo and cfg.get("driver"):
        check_driver(str(cfg.driver), driver_agent, driver_args)
    bar = tqdm(total=len(todo), desc=f"collect ({len(results)} done before)", unit="clip", dynamic_ncols=True)
    if workers == 1 or len(todo) <= 1:
        for task in todo:
            results.append(collect_route(task))
            _tick(bar, results)
    else:
        # spawn: safe when the caller (e.g. a training process) already runs threads
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=ctx) as pool:
            futures = {pool.submit(collect_route, task): task for task in todo}
            for fut in as_completed(futures):
                task = futures[fut]
                try:
                    results.append(fut.result())
                except BrokenProcessPool as e:  # a worker died (killed, out of memory)
                    r = task.route
                    results.append(RouteResult(r.id, r.scenario, clip_name(r.scenario, r.id, r.weather, r.town),
                                               "failed", error=f"worker process died: {e}"))
                _tick(bar, results)
    bar.close()
    summary = summarise(results, out, time.perf_counter() - t0)
    record = summary.to_dict()
    (out / SUMMARY_FILE).write_text(json.dumps(record, indent=1))
    with open(out / HISTORY_FILE, "a") as f:  # one write per line: collections beside each other stay whole
        f.write(json.dumps({"finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **record}) + "\n")
    print(format_summary(summary))
    return summary


def collect_clips(**overrides: Any) -> CollectSummary:
    """`collect` with keyword overrides, e.g. `collect_clips(routes="train", out=path, workers=2)`."""
    return collect(overrides)


def _tick(bar: tqdm, results: list[RouteResult]) -> None:
    n = {s: sum(r.status == s for r in results) for s in ("written", "failed")}
    bar.set_postfix(written=n["written"], failed=n["failed"], frames=sum(r.frames for r in results), refresh=False)
    bar.update(1)


def summarise(results: list[RouteResult], out: Path, seconds: float) -> CollectSummary:
    per: dict[str, dict[str, int]] = {}
    for r in sorted(results, key=lambda r: r.scenario):
        p = per.setdefault(r.scenario, {"written": 0, "skipped": 0, "failed": 0, "frames": 0})
        p[r.status] += 1
        p["frames"] += r.frames
    return CollectSummary(
        out=str(out), routes=len(results),
        written=sum(r.status == "written" for r in results),
        skipped=sum(r.status == "skipped" for r in results),
        failed=[{"route_id": r.route_id, "clip": r.name, "error": r.error} for r in results if r.status == "failed"],
        frames_written=sum(r.frames for r in results if r.status == "written"),
        frames_skipped=sum(r.frames for r in results if r.status == "skipped"),
        bytes_written=sum(r.bytes for r in results if r.status == "written"),
        bytes_total=sum(r.bytes for r in results if r.status != "failed"),
        seconds=round(seconds, 2), per_scenario=per,
        expert_not_clean=sorted(f"{r.name} ({r.expert_status})" for r in results
                                if r.status == "written" and r.expert_success is False),
        dagger=dagger_summary(results),
    )


def dagger_summary(results: Sequence[RouteResult]) -> dict[str, Any] | None:
    """Over the DAgger roll-outs written in this call: how much the learner drove, the
    expert's takeovers by trigger, and how many roll-outs ended stuck after a collision
    (clips skipped as finished before are not re-read). None when no result has a gate."""
    gates = [r.gate for r in results if r.status == "written" and r.gate is not None]
    if not gates:
        return None
    learner, expert = sum(g["learner_steps"] for g in gates), sum(g["expert_steps"] for g in gates)
    takeovers: dict[str, int] = {}
    for g in gates:
        for k, v in g["takeovers"].items():
            takeovers[k] = takeovers.get(k, 0) + v
    return {"clips": len(gates), "learner_steps": learner, "expert_steps": expert,
            "learner_share": round(learner / max(1, learner + expert), 4),
            "takeovers": dict(sorted(takeovers.items())), "ended_stuck": sum(bool(g["ended_stuck"]) for g in gates)}


def format_summary(s: CollectSummary) -> str:
    mb = 1 / (1 << 20)
    lines = [
        f"collect: {s.routes} routes -> {s.out}  ({s.seconds:.1f} s)",
        f"  written {s.written}, skipped {s.skipped} (finished before), failed {len(s.failed)}",
        f"  frames: {s.frames_written} written, {s.frames_skipped} in skipped clips",
        f"  disk: {s.bytes_written * mb:.1f} MB written, {s.bytes_total * mb:.1f} MB for this route set",
        f"  {'scenario':<42} {'written':>7} {'skipped':>7} {'failed':>6} {'frames':>7}",
    ]
    for name, p in s.per_scenario.items():
        lines.append(f"  {name:<42} {p['written']:>7} {p['skipped']:>7} {p['failed']:>6} {p['frames']:>7}")
    if s.dagger:
        d = s.dagger
        took = ", ".join(f"{k} {v}" for k, v in d["takeovers"].items()) or "none"
        lines.append(f"  DAgger roll-outs written: {d['clips']}; the learner drove {100 * d['learner_share']:.1f} % "
                     f"of their {d['learner_steps'] + d['expert_steps']} steps; expert takeovers "
                     f"{sum(d['takeovers'].values())} ({took}); {d['ended_stuck']} ended stuck after a collision")
    if s.expert_not_clean:
        lines.append(f"  {len(s.expert_not_clean)} clips whose drive was not a success "
                     f"(kept; meta.json has the record): {', '.join(s.expert_not_clean)}")
    for f in s.failed:
        lines.append(f"  FAILED route {f['route_id']} ({f['clip']}): {f['error']}")
    lines.append(f"  summary: {Path(s.out) / SUMMARY_FILE} (every collection into the folder: {HISTORY_FILE})")
    return "\n".join(lines)


def main() -> None:
    import hydra

    @hydra.main(config_path=str(CONF_DIR), config_name="collect", version_base="1.3")
    def _run(cfg) -> None:
        summary = collect(cfg)
        if summary.failed:
            sys.exit(1)

    _run()


if __name__ == "__main__":
    main()
