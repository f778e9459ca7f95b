"""Does a trained run read the image, or its own speed? A test for causal confusion.

    python -m deepsight.drive.confusion RUN [CLIPS] [--samples 60] [--speeds 0 8] [--csv FILE]
    python -m deepsight.drive.confusion RUN [CLIPS] --approach [--samples 200]

Behaviour cloning from observation histories learns to repeat the ego's own motion where
the data lets it (de Haan et al., "Causal Confusion in Imitation Learning", NeurIPS 2019;
Wen et al., "Fighting Copycat Agents", NeurIPS 2020): the expert drives slowly when a car
is close ahead, so "slow" predicts "car ahead" as well as the image does. On the run's own
validation samples, split by the annotation's flag "an agent in the ego lane within 15 m"
(or the run's `data.hazard_headway_s` range: the label its hazard head learned),
this reads every sample several times: as recorded, with the ego's speed replaced by each
of `--speeds` (acceleration 0), and with the history frames replaced by the current front
frame (a camera that shows no motion). Per flag and input it reports the share of samples
whose hazard head (model.hazard_head) says "agent ahead" (p >= 0.5), the mean speed the
target-speed head asks (model.speed_head) and the plan's mean speed over its 2 s (over the
plans that decoded; `fallbacks` counts the others, whose constant-velocity fallback
would only echo the input's speed). A run
that reads the image keeps its hazard answer when only the speed number changes; one that
reads the number loses it at speed and finds hazards at rest. A run trained with
`model.ego_motion=false` never sees the number, so its speed rows equal the recorded one.

`--approach` asks the same of the path: does the far command point (`model.ego_far_route`,
the route ~50 m ahead) make the plan turn before the junction? Among the samples where the
expert drives straight on at speed (label within `STRAIGHT_M` of the lane at 2 s, the near
target point within 1 m of it), those whose far point lies more than `TURN_M` to the side
(a turn ahead) against those whose far point is straight ahead (a control), it reads each as
recorded, at each of `--speeds`, and with the far point moved straight ahead at its own
distance (command lane-follow): the share of plans more than 1 m to the side at 2 s
(`early_turn_%`) and their mean offset there. A run that turns only where the near target
point does keeps its plan when the far point moves; a run trained with
`model.ego_far_route=false` never sees it, so its "far straight" row equals the recorded one.

Samples are the run's val split of its clips (as its training split them), or every clip
of CLIPS when those are not the run's; up to --samples per flag, evenly spread. Each row is
a real forward pass through the run, the sample built by the training code.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from tqdm import tqdm

from deepsight.conventions import LANEFOLLOW
from deepsight.data.label_stats import show
from deepsight.data.samples import SampleBuilder, index_samples
from deepsight.data.scene_facts import HAZARDS
from deepsight.drive.manoeuvres import run_samples
from deepsight.geometry import plan_speed
from deepsight.model.run import load_run

COLUMNS = ["flag", "input", "samples", "ego_v", "hazard_%", "head_v", "plan_v", "fallbacks"]
FLAG = HAZARDS.index("agent_ahead")
APPROACH_COLUMNS = ["group", "input", "samples", "ego_v", "early_turn_%", "lateral_2s_m", "fallbacks"]
STRAIGHT_M = 0.3  # the label's largest offset at 2 s for "the expert drives straight on"
TURN_M = 5.0  # the far point's offset beyond which the route turns ahead


def inputs(sample: dict[str, Any], speeds: Sequence[float]) -> dict[str, dict[str, Any]]:
    """The sample as recorded and with each change this test makes, by name."""
    out = {"recorded": sample}
    for v in speeds:
        out[f"speed={v:g}"] = {**sample, "speed": float(v), "acceleration": np.zeros(2, np.float32)}
    if "history" in sample:  # [H, h, w, 3]: the current front frame H times
        front = np.asarray(sample["images"])[:1]
        out["static history"] = {**sample, "history": np.repeat(front, len(sample["history"]), 0)}
    return out


def approach_inputs(sample: dict[str, Any], speeds: Sequence[float]) -> dict[str, dict[str, Any]]:
    """The sample as recorded, at each speed, and with its far point straight ahead."""
    out = {k: v for k, v in inputs(sample, speeds).items() if k != "static history"}
    far = np.asarray(sample["far_point"], np.float32)
    out["far straight"] = {**sample, "far_point": np.array([np.linalg.norm(far), 0.0], np.float32),
                           "command_far": LANEFOLLOW}
    return out


def approach_table(run: str | Path, clips_root: str | Path | None = None, samples: int = 60,
                   speeds: Sequence[float] = (2.0,), min_speed: float = 5.0, turn_m: float = TURN_M,
                   progress: bool = True) -> pd.DataFrame:
    """One row per (group, input) with APPROACH_COLUMNS (unrounded): see the module docstring."""
    loaded = load_run(run)
    rs = run_samples(loaded, clips_root)
    keys = [k for k in index_samples(rs.clips, 5, history=0) if rs.split[k.clip] in ("val", "other")]
    motion = SampleBuilder(rs.clips, cameras=(), load_images=False, labels=rs.labels, pad_history=True)
    groups: dict[str, list[int]] = {"turn_ahead": [], "straight_ahead": []}
    for i, k in enumerate(keys):
        s = motion(k)
        if s["speed"] < min_speed or abs(float(s["waypoints"][-1][1])) > STRAIGHT_M \
                or abs(float(s["target_point"][1])) > 1.0:
            continue
        far = abs(float(s["far_point"][1]))
        if far > turn_m:
            groups["turn_ahead"].append(i)
        elif far <= STRAIGHT_M:
            groups["straight_ahead"].append(i)
    picked = {g: np.asarray(idx)[np.linspace(0, len(idx) - 1, min(samples, len(idx))).astype(int)] if idx
              else np.asarray(idx, int) for g, idx in groups.items()}
    bar = tqdm(total=sum(len(i) for i in picked.values()), desc="samples", unit="sample", disable=not progress)
    rows = []
    for group, idx in picked.items():
        got: dict[str, list[float]] = {}
        ego_v = []
        for i in idx:
            sample = rs.builder(keys[i])
            ego_v.append(float(sample["speed"]))
            for name, s in approach_inputs(sample, speeds).items():
                with torch.no_grad():
                    p = loaded.model.predict(loaded.processor([s], targets=False))[0]
                # a fallback drives straight on whatever the input: counted, not averaged in
                got.setdefault(name, []).append(abs(float(np.asarray(p.waypoints)[-1, 1])) if p.ok else np.nan)
            bar.update(1)
        if not len(idx):  # said, not dropped: no such sample among the clips
            rows.append({"group": group, "input": "recorded", "samples": 0, "ego_v": None, "early_turn_%": None,
                         "lateral_2s_m": None, "fallbacks": 0})
        for name, lat in got.items():
            a = np.array(lat, float)
            ok = a[~np.isnan(a)]
            rows.append({"group": group, "input": name, "samples": len(a), "ego_v": float(np.mean(ego_v)),
                         "early_turn_%": 100 * float((ok > 1.0).mean()) if len(ok) else None,
                         "lateral_2s_m": float(ok.mean()) if len(ok) else None,
                         "fallbacks": int(np.isnan(a).sum())})
    bar.close()
    return pd.DataFrame(rows, columns=APPROACH_COLUMNS)


def confusion_table(run: str | Path, clips_root: str | Path | None = None, samples: int = 60,
                    speeds: Sequence[float] = (0.0, 8.0), progress: bool = True) -> pd.DataFrame:
    """One row per (flag, input) with the module docstring's columns (unrounded)."""
    loaded = load_run(run)
    cfg = loaded.model.cfg
    rs = run_samples(loaded, clips_root)
    clips, builder = rs.clips, rs.builder
    keys = [k for k in index_samples(clips, 5, history=0) if rs.split[k.clip] in ("val", "other")]
    # the flags through the training code: an annotation without boxes is a ClipError naming its file
    flagger = SampleBuilder(clips, cameras=(), load_images=False, labels=rs.labels, pad_history=True, hazards=True,
                            hazard_headway_s=float(rs.data.get("hazard_headway_s") or 0.0))  # the run's own label
    flags = np.array([flagger(k)["hazards"][FLAG] > 0.5 for k in keys], bool)
    groups = {"agent_ahead": np.flatnonzero(flags), "clear": np.flatnonzero(~flags)}
    picked = {g: idx[np.linspace(0, len(idx) - 1, min(samples, len(idx))).astype(int)] if len(idx) else idx
              for g, idx in groups.items()}
    bar = tqdm(total=sum(len(i) for i in picked.values()), desc="samples", unit="sample", disable=not progress)
    rows = []
    for flag, idx in picked.items():
        got: dict[str, list[tuple[float, float, float]]] = {}
        ego_v = []
        for i in idx:
            sample = builder(keys[i])
            ego_v.append(float(sample["speed"]))
            for name, s in inputs(sample, speeds).items():
                with torch.no_grad():
                    p = loaded.model.predict(loaded.processor([s], targets=False))[0]
                # a plan that did not decode is the constant-velocity fallback of the input's
                # speed: counted, and left out of plan_v (it would echo the number)
                v = float(plan_speed(np.asarray(p.waypoints, float), cfg.actions.dt)) if p.ok else np.nan
                hz = p.hazards[FLAG] if p.hazards is not None else np.nan
                got.setdefault(name, []).append((hz, np.nan if p.speed is None else p.speed, v))
            bar.update(1)
        if not len(idx):  # said, not dropped: no sample of this flag among the clips
            rows.append({"flag": flag, "input": "recorded", "samples": 0, "ego_v": None, "hazard_%": None,
                         "head_v": None, "plan_v": None, "fallbacks": 0})
        for name, vals in got.items():
            a = np.array(vals, float)  # [n, 3]: hazard p, head v, plan v
            rows.append({"flag": flag, "input": name, "samples": len(a), "ego_v": float(np.mean(ego_v)),
                         "hazard_%": None if np.isnan(a[:, 0]).all() else 100 * float((a[:, 0] >= 0.5).mean()),
                         "head_v": None if np.isnan(a[:, 1]).all() else float(a[:, 1].mean()),
                         "plan_v": None if np.isnan(a[:, 2]).all() else float(np.nanmean(a[:, 2])),
                         "fallbacks": int(np.isnan(a[:, 2]).sum())})
    bar.close()
    return pd.DataFrame(rows, columns=COLUMNS)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deepsight.drive.confusion", description=__doc__.split("\n\n")[0])
    p.add_argument("run", help="a run folder or .ckpt (deepsight.model.load_run)")
    p.add_argument("clips", nargs="?", default=None, help="a clips folder (default: the run's data.clips)")
    p.add_argument("--samples", type=int, default=60, help="samples per flag (agent ahead, clear), or per group with --approach")
    p.add_argument("--speeds", type=float, nargs="+", default=None,
                   help="ego speeds (m/s) to read each at (default 0 8; with --approach, 2)")
    p.add_argument("--approach", action="store_true",
                   help="the path instead: does the far command point turn the plan before the junction?")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--csv", type=Path, default=None, help="also write the table here")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    if a.approach:
        show(approach_table(a.run, a.clips, a.samples, a.speeds or [2.0]).round(2), a.csv,
             f"early_turn_%: plans more than 1 m to the side at 2 s where the expert drives straight on "
             f"(label within {STRAIGHT_M} m); lateral_2s_m: their mean offset there; ego_v: the recorded speed")
        return 0
    show(confusion_table(a.run, a.clips, a.samples, a.speeds or [0.0, 8.0]).round(2),
         a.csv, "hazard_%: samples whose hazard head says 'agent ahead' (p >= 0.5); head_v / plan_v: mean m/s "
                "the speed head asks / the plan drives over its 2 s; ego_v: the recorded speed")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
