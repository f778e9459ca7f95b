"""The trained DeepSight model as a closed-loop agent (`agent=deepsight`).

    python -m deepsight.evaluate agent=deepsight agent.run=runs/train/full/seed0 routes=dev10

Each step the agent records the observation into `LiveFrames`; every `hz / replan_hz`
steps (2 Hz by default: one replan per 0.5 s, the spacing of the history frames, so a
replan's history images are earlier replans' front images, already encoded) it builds
the sample with the training code (`SampleBuilder` over the live frames), runs the frozen
vision tower on the images it has not encoded yet, prefills and decodes greedily
(`DeepSightModel.predict`, grammar-constrained) and keeps the planned trajectory.
Between replans it hands the world's trajectory follower that same plan, re-sampled
along time from the replan (0.5 .. 2.0 s after *now*, extrapolated past its end at the
last segment's velocity) and expressed in the current ego frame: as the expert does, the
follower always gets positions 0.5 s apart starting at the ego.

`subcell` > 0 reads each waypoint as the local probability-weighted mean of the cells
around the greedy token (`ActionTokenizer.refine`): the tokens, and so the decisions, are
the greedy ones; only the points get finer than the 0.5 m grid.

`speed`: what sets the plan's speed along its path. "auto" (default): "head" for a run
trained with the head, else "plan". "plan": the waypoints as generated. "head": the run's
target-speed head (`model.speed_head`; TCP and TransFuser++
drive their longitudinal control by such a head): the plan's path, re-timed to the head's
speed (`retime`). "min": the slower of the two, so either can brake. A malformed
generation keeps its fallback (below) whatever the head says.

`speed_quantile` (off unless given, `+agent.speed_quantile=0.3`): read the head's speed as
that quantile of its distribution instead of its expected value (`head_quantile`): where
the head is torn between braking and going on, the mean is a speed neither choice would
drive, and a low quantile brakes when braking is likely, a cautious readout of the same
trained head (no retraining). Needs the head (`speed` head or min, or auto on a run with it).

`path` (a diagnostic, not the paper's agent; `+agent.path=route`): "plan" (default) drives
the plan's own path; "route" drives the route's centre line instead (what constant speed
follows), timed by the speed above (the head's, or the plan's own): the model decides only
how fast. Against the same run with its own path it splits the score lost to where the
plan goes (turns cut, lanes left) from the score lost to when it brakes. A malformed
generation keeps its fallback here too.

`hazard_brake` (off unless given, `+agent.hazard_brake=0.5`): a run trained with the hazard
head (`model.hazard_head`) holds at rest for the replan whenever one of the head's flags
(an agent ahead in the lane, a red light) has probability >= this: a safety stop on the
model's own perception, as InterFuser's safety controller stops on its predicted traffic
state. The probabilities undo `loss.hazard_pos_weight` (`DeepSightModel._hazards`): a head
trained with positives weighed 6x would otherwise say 0.86 where it means 0.5. A malformed
generation keeps its fallback here too. Each replan logs the head's probabilities;
agent.json counts the held replans.

`creep` (off unless given, `+agent.creep=10`): the unblocking rule of TransFuser's agent
(Chitta et al., PAMI 2022, which creeps forward after a long standstill): once the car has
stood `creep` seconds (< 0.1 m/s) while its plan keeps it there and none of the hazard
head's flags is raised (p below `hazard_brake`, else 0.5; a run without the head: no flag
to check), the replans of the next `creep_s` seconds drive the plan's path at `creep_speed`,
then the standstill clock starts again. A learner at rest mostly saw waiting in its data
(the inertia problem), so a stop whose cause has gone can otherwise last to the route's
blocked limit. It never overrides the hazard brake (a raised flag is what holds it) and
never slows a plan. agent.json counts the creeps and the replans crept.

A malformed generation (`Prediction.ok` False) falls back to constant velocity straight
ahead at the current speed (`deepsight.model.action_tokens`); every fallback is counted
and reported with its reason. `finish()` returns the route's per-replan log
(predictions.jsonl) and counters (agent.json), which the evaluator writes and sums.

Deterministic: the same run on the same route gives the same record (torch on
`threads` CPU threads, greedy decoding, a seeded world).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from deepsight.data.samples import SampleBuilder, SampleKey
from deepsight.drive.live import LiveFrames, LiveVision
from deepsight.geometry import plan_speed
from deepsight.model.run import RunError, find_checkpoint, load_run
from deepsight.sim.agents import HeldPlan, RouteAhead
from deepsight.sim.controller import aim_point
from deepsight.sim.routes import RouteSpec
from deepsight.sim.state import MapGeometry, Observation, Trajectory

FALLBACK = "constant velocity straight ahead at the current speed"
AT_REST = 0.1  # m/s: the standstill the creep rule times (the evaluator's blocked test uses the same)


# agent.cot: the run decides when to think (adaptive), or its CoT span is forced closed
# (never) or open (always): a diagnostic of what the CoT does to the plan, not a paper row
COT_MODES: dict[str, bool | None] = {"adaptive": None, "never": False, "always": True}
SPEED_MODES = ("auto", "plan", "head", "min")
PATH_MODES = ("plan", "route")


def resolve_speed(speed: str, speed_head: bool) -> str:
    """The speed mode a run drives by: `auto` is its head where it has one, else its plan."""
    if speed not in SPEED_MODES:
        raise ValueError(f"agent.speed={speed!r}: must be one of {SPEED_MODES}")
    return ("head" if speed_head else "plan") if speed == "auto" else speed


def run_has_speed_head(run: str, checkpoint: str = "last") -> bool:
    """Whether a run (folder or .ckpt) was trained with `model.speed_head`, read from its
    checkpoint's recorded model config without building the model."""
    ckpt, _ = find_checkpoint(run, checkpoint)
    try:
        hp = torch.load(ckpt, map_location="cpu", weights_only=True, mmap=True).get("hyper_parameters") or {}
    except Exception as e:  # a truncated or foreign file: say which, as load_run does
        raise RunError(f"{ckpt}: not a readable checkpoint ({type(e).__name__}: {e})") from e
    return bool(((hp.get("model_config") or {}).get("model") or {}).get("speed_head", False))


def head_quantile(probs: list[float], q: float) -> float:
    """The q-quantile (m/s) of a speed head's distribution over whole m/s bins, each bin's
    mass spread evenly over [k - 0.5, k + 0.5] (the two-hot labels put a speed between
    its two bins), clamped at 0: the speed below which the head puts probability q."""
    p = np.clip(np.asarray(probs, dtype=np.float64), 0.0, None)
    p = p / p.sum()
    cdf = np.cumsum(p)
    k = min(int(np.searchsorted(cdf, q)), len(p) - 1)  # the first bin whose CDF reaches q (rounding: the last)
    below = cdf[k - 1] if k > 0 else 0.0
    return max(0.0, k - 0.5 + (q - below) / max(p[k], 1e-12))


def retime(plan: np.ndarray, speed: float, dt: float) -> np.ndarray:
    """The plan's path [A, 2] driven at `speed` m/s: the points speed * dt * k (k = 1..A)
    metres along [origin, plan...], extrapolated past its end (straight ahead when the
    plan stays at the origin)."""
    return np.stack([aim_point(plan, max(speed, 0.0) * dt * k) for k in range(1, len(plan) + 1)])


class DeepSightAgent:
    """See the module docstring. `run`: a run folder or a .ckpt (`deepsight.model.load_run`)."""

    name = "deepsight"

    def __init__(self, run: str, checkpoint: str = "last", replan_hz: float = 2.0, hz: float = 10.0,
                 threads: int | None = 1, constrained: bool = True, cot: str = "adaptive", subcell: int = 0,
                 speed: str = "auto", hazard_brake: float | None = None, path: str = "plan",
                 speed_quantile: float | None = None, creep: float | None = None, creep_speed: float = 1.5,
                 creep_s: float = 1.5):
        if not run:
            raise ValueError("agent=deepsight needs agent.run=<run folder or .ckpt>, e.g. runs/train/full/seed0")
        if replan_hz <= 0 or abs(hz / replan_hz - round(hz / replan_hz)) > 1e-6:
            raise ValueError(f"agent.replan_hz={replan_hz} must divide the world's {hz} Hz")
        if cot not in COT_MODES:
            raise ValueError(f"agent.cot={cot!r}: must be one of {sorted(COT_MODES)}")
        self.force_cot = COT_MODES[cot]
        if int(subcell) != subcell or subcell < 0:
            raise ValueError(f"agent.subcell={subcell!r}: must be a whole number of cells >= 0 (0 = cell centres)")
        self.subcell = int(subcell)
        resolve_speed(speed, False)  # a bad value fails before the run loads
        if path not in PATH_MODES:
            raise ValueError(f"agent.path={path!r}: must be one of {PATH_MODES}")
        self.path = path
        self.route: RouteAhead | None = None
        if threads:
            torch.set_num_threads(int(threads))
        self.loaded = load_run(run, checkpoint)
        self.model, self.processor = self.loaded.model, self.loaded.processor
        if speed in ("head", "min") and not self.model.cfg.model.speed_head:
            raise ValueError(f"agent.speed={speed}: the run {run} has no target-speed head (train it with "
                             "model.speed_head=true)")
        self.speed_mode = resolve_speed(speed, self.model.cfg.model.speed_head)
        if speed_quantile is not None:
            if isinstance(speed_quantile, bool) or not isinstance(speed_quantile, int | float) \
                    or not 0.0 < float(speed_quantile) < 1.0:
                raise ValueError(f"agent.speed_quantile={speed_quantile!r}: must be a probability in (0, 1)")
            if self.speed_mode == "plan":
                raise ValueError(f"agent.speed_quantile reads the target-speed head: the run {run} drives by its "
                                 "plan (agent.speed=plan, or a run without model.speed_head)")
        self.speed_quantile = None if speed_quantile is None else float(speed_quantile)
        if hazard_brake is not None:
            if isinstance(hazard_brake, bool) or not isinstance(hazard_brake, int | float) \
                    or not 0.0 < float(hazard_brake) <= 1.0:
                raise ValueError(f"agent.hazard_brake={hazard_brake!r}: must be a probability in (0, 1]")
            if not self.model.cfg.model.hazard_head:
                raise ValueError(f"agent.hazard_brake: the run {run} has no hazard head (train it with "
                                 "model.hazard_head=true)")
        self.hazard_brake = None if hazard_brake is None else float(hazard_brake)
        for key, value in (("creep", creep), ("creep_speed", creep_speed), ("creep_s", creep_s)):
            if (value is not None or key != "creep") and (isinstance(value, bool)
                                                         or not isinstance(value, int | float) or value <= 0):
                raise ValueError(f"agent.{key}={value!r}: must be a positive number of "
                                 f"{'m/s' if key == 'creep_speed' else 'seconds'}")
        self.creep = None if creep is None else float(creep)
        self.creep_speed, self.creep_steps = float(creep_speed), max(1, round(float(creep_s) * hz))
        inp = self.loaded.inputs
        self.cameras, self.history_camera = list(inp["cameras"]), str(inp["history_camera"])
        self.jpeg_quality = inp.get("jpeg_quality")
        self.every = round(hz / replan_hz)
        self.hz, self.replan_hz, self.constrained = hz, replan_hz, constrained
        self.dt = self.model.cfg.actions.dt
        self.vision = LiveVision(self.model, self.processor, self.cameras, self.history_camera, pad_history=True)
        self._reset_state()
        self.sensors: set[str] = self.frames.sensors

    def _reset_state(self) -> None:
        self.frames = LiveFrames(self.cameras, self.history_camera, self.jpeg_quality)
        self.vision.reset()
        # pad_history: a route starts at rest, so the history before frame 0 is frame 0. Live
        # frames store the yaw itself (ego_fields), whatever heading convention the run's
        # training clips had (data.theta_offset turned theirs into yaw): no offset here.
        self.builder = SampleBuilder([self.frames], self.cameras, self.history_camera, theta_offset=0.0,
                                     vision=self.vision, pad_history=True, with_targets=False)
        self.held = HeldPlan(self.dt)
        self.log: list[dict[str, Any]] = []
        self.failures: dict[str, int] = {}
        self.cot_fired = 0
        self.hazard_held = 0
        self.rest_s, self.creep_until, self.creeps, self.crept = 0.0, -1, 0, 0
        self.parts: dict[str, float] = {}

    @staticmethod
    def resolved_config(plain: dict[str, Any]) -> dict[str, Any]:
        """This agent's config as it drives, for the evaluation's identity
        (`deepsight.evaluate.evaluation_identity`): `speed` auto (or absent) becomes the mode
        it resolves to for the run; plan stays absent, as evaluations before `auto` recorded it."""
        if plain.get("speed", "auto") != "auto" or not plain.get("run"):
            return plain
        out = {k: v for k, v in plain.items() if k != "speed"}
        if run_has_speed_head(str(plain["run"]), str(plain.get("checkpoint", "last"))):
            out["speed"] = "head"
        return out

    def reset(self, route: RouteSpec, geometry: MapGeometry) -> None:
        self._reset_state()
        self.route = RouteAhead(geometry.route) if self.path == "route" else None

    @torch.no_grad()
    def _replan(self, t: int, obs: Observation) -> None:
        t0 = time.perf_counter()
        sample = self.builder(SampleKey(0, t))
        batch = self.processor([sample], targets=False)
        t1 = time.perf_counter()
        timing: dict[str, float] = {}
        pred = self.model.predict(batch, constrained=self.constrained, timing=timing, force_cot=self.force_cot,
                                  subcell=self.subcell)[0]
        t2 = time.perf_counter()
        parts = {"inputs": t1 - t0, **timing, "total": t2 - t0}
        for k, v in parts.items():
            self.parts[k] = self.parts.get(k, 0.0) + v
        if not pred.ok:
            self.failures[pred.reason] = self.failures.get(pred.reason, 0) + 1
        if pred.cot is not None:
            self.cot_fired += 1
        plan = pred.waypoints
        v = None
        head_v = pred.speed
        if self.speed_quantile is not None and pred.speed_probs is not None:
            head_v = head_quantile(pred.speed_probs, self.speed_quantile)
        if self.speed_mode != "plan" and pred.ok:
            v = head_v if self.speed_mode == "head" else min(head_v, float(plan_speed(plan, self.dt)))
        if self.hazard_brake is not None and pred.ok and max(pred.hazards) >= self.hazard_brake:
            v = 0.0
            self.hazard_held += 1
        creeping = self._creeping(t, pred, float(plan_speed(plan, self.dt)) if v is None else v)
        if creeping:
            v = self.creep_speed
        if self.route is not None and pred.ok:
            v = float(plan_speed(plan, self.dt)) if v is None else v
            plan = self.route.points(obs, max(v, 0.0) * self.dt * np.arange(1, len(plan) + 1))
        elif v is not None:
            plan = retime(plan, v, self.dt)
        self.held.set(plan, obs)
        self.log.append({"frame": t, "t": round(obs.t, 3), "speed": round(float(sample["speed"]), 3),
                         "target_point": [round(float(v), 3) for v in sample["target_point"]],
                         "command": int(sample["command"]),
                         "waypoints": [[round(float(x), 3), round(float(y), 3)] for x, y in self.held.plan],
                         "ok": bool(pred.ok), "reason": pred.reason, "cot": pred.cot,
                         "head_speed": None if pred.speed is None else round(pred.speed, 3),
                         **({} if self.speed_quantile is None else {"head_quantile_speed": round(head_v, 3)}),
                         **({} if self.creep is None else {"creep": creeping}),
                         "hazards": None if pred.hazards is None else [round(p, 4) for p in pred.hazards],
                         "cot_truncated": bool(pred.cot_truncated), "world_error": None,
                         "latency_s": round(t2 - t0, 5),
                         "latency_parts_s": {k: round(v, 5) for k, v in parts.items()}})

    def _creeping(self, t: int, pred: Any, v: float) -> bool:
        """Whether this replan creeps (the module docstring's `creep`); counts it."""
        if self.creep is None or not pred.ok or v >= self.creep_speed:
            return False
        if pred.hazards is not None and max(pred.hazards) >= (self.hazard_brake or 0.5):
            return False
        if t >= self.creep_until:
            if self.rest_s < self.creep:
                return False
            self.creep_until, self.creeps = t + self.creep_steps, self.creeps + 1
        self.crept += 1
        return True

    def act(self, obs: Observation) -> Trajectory:
        t = self.frames.add(obs)
        # the standstill clock: stopped while the creep window runs, restarted after it
        self.rest_s = 0.0 if t < self.creep_until or obs.ego.speed >= AT_REST else self.rest_s + 1.0 / self.hz
        if self.held.plan is None or t % self.every == 0:
            self._replan(t, obs)
        return self.held.now(obs)

    def finish(self) -> dict[str, Any]:
        """The route's log and counters (the evaluator writes predictions.jsonl, agent.json)."""
        n = len(self.log)
        return {
            "agent": self.name, "run": str(self.loaded.run_dir or self.loaded.checkpoint), "speed": self.speed_mode,
            "path": self.path, "speed_quantile": self.speed_quantile,
            "checkpoint": str(self.loaded.checkpoint), "replan_hz": self.replan_hz, "replans": n,
            "decode_failures": dict(self.failures), "fallback": FALLBACK, "cot_fired": self.cot_fired,
            "hazard_brake": self.hazard_brake, "hazard_held": self.hazard_held,
            "creep": self.creep, "creeps": self.creeps, "crept": self.crept,
            "latency_parts_s": {k: v / max(n, 1) for k, v in self.parts.items()},
            "predictions": self.log,
        }
