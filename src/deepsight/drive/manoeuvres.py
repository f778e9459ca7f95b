"""What a trained run reproduces of what its labels teach, open loop: on the samples whose
label brakes, brakes hard, turns, pulls away or waits (`deepsight.data.label_stats`'
categories; `wait`: at rest and not pulling away), does the run's own plan do the same?
Per clip source (clean, DART, DAgger) and per the run's split (train / val, as its
training split the clips; `other` for clips it never saw); with `--by-light M`, also per
the state of the ego's traffic light within M m (red, green, none): a run that pulls
away at rest as often at a red light as at a green one has not learned when to go.

    python -m deepsight.drive.manoeuvres RUN [CLIPS] [--per-group 40] [--by-light 25] [--csv FILE]

A plan reproduces a label's category when it falls in the same category by the same
thresholds (a turn: to the same side). `plan/cv` and `label/cv` are the mean 2 s endpoints
as a fraction of constant velocity's: a plan at 1.00 where the label brakes to 0.5 keeps
driving. `first tf/cv` is the same fraction for the first waypoint the run generates
(the 0.5 s one, or the 2 s one with actions.order=far_first), the mean of its token
distribution when the run reads the sample with its labels (teacher-forced, CoT
placeholder); `first label/cv` is that waypoint's label. For a run with a target-speed
head (`model.speed_head`), `head v/v0` is the head's speed as a fraction of the ego's,
beside `label v/v0`, the label plan's mean speed (what the head is trained on). Decoding is autoregressive, so
that token is the decision the later ones follow (n/a for the codes world, whose
trajectory reads the generated codes). This separates "never learned it" (train split) from "does not generalise" (val,
other), which closed-loop scores cannot. Up to --per-group samples per (source, split,
category), evenly spread; each is a real forward pass through the run (the sample built
by the training code, images and all).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from tqdm import tqdm

from deepsight.data.balance import motions
from deepsight.data.clips import Clip, find_clips
from deepsight.data.datamodule import split_clips
from deepsight.data.label_stats import clip_source, label_masks, show
from deepsight.data.samples import SampleBuilder, index_samples
from deepsight.data.scene_facts import red_light
from deepsight.geometry import plan_speed
from deepsight.model.run import load_run

CATEGORIES = ("brake", "hard_brake", "turn", "pull_away", "wait")
COLUMNS = ["source", "split", "light", "category", "samples", "reproduced_%", "label/cv", "plan/cv",
           "first label/cv", "first tf/cv", "label v/v0", "head v/v0"]
LIGHTS = {True: "red", False: "green", None: "none"}


def categories(speed: np.ndarray, waypoints: np.ndarray) -> dict[str, np.ndarray]:
    """label_stats' masks plus `wait`: at rest, and not pulling away."""
    m = label_masks(speed, waypoints)
    return {**m, "wait": m["rest"] & ~m["pull_away"]}
RATIOS = ("brake", "hard_brake")  # categories whose endpoints are compared with constant velocity's
MOVING = ("brake", "hard_brake", "turn")  # categories of moving samples (at rest, cv's distance is 0)


def run_splits(clips: list, results: dict, root: Path) -> list[str]:
    """train | val per clip as the run's training split them (same folder and clips), else other."""
    cfg = (results.get("config") or {}).get("data") or {}
    same = Path(str(cfg.get("clips", ""))).resolve() == root.resolve() and \
        results.get("data", {}).get("clips") == len(clips)
    if not same or "val_fraction" not in cfg:
        return ["other"] * len(clips)
    val = set(split_clips(clips, float(cfg["val_fraction"]))[1])
    return ["val" if i in val else "train" for i in range(len(clips))]


@dataclass(frozen=True)
class RunSamples:
    """What the open-loop checks read a run's samples with (`run_samples`)."""

    clips: list[Clip]
    builder: SampleBuilder  # the run's input samples: its cameras, history camera, yaw offset, labels
    split: list[str]  # each clip's split (`run_splits`)
    labels: str  # the run's data.labels
    data: dict[str, Any]  # the run's data config as recorded (empty for a run without one)


def run_samples(loaded: Any, clips_root: str | Path | None = None) -> RunSamples:
    """A loaded run's clips (CLIPS, else its data.clips, read in its format) and how it read them."""
    inp = loaded.inputs
    data_cfg = dict((loaded.results.get("config") or {}).get("data") or {})
    root = Path(clips_root or data_cfg.get("clips") or "data/clips/embedded")
    clips = find_clips(root, fmt=str(data_cfg.get("format") or "embedded")).clips  # read as the run read them
    if not clips:
        raise ValueError(f"{root}: no readable clip")
    labels = str(data_cfg.get("labels", "expert_plan"))
    builder = SampleBuilder(clips, list(inp["cameras"]), str(inp["history_camera"]), labels=labels,
                            theta_offset=float(inp.get("theta_offset", 0.0)), pad_history=True)
    return RunSamples(clips, builder, run_splits(clips, loaded.results, root), labels, data_cfg)


def manoeuvre_table(run: str | Path, clips_root: str | Path | None = None, per_group: int = 40,
                    progress: bool = True, by_light: float | None = None) -> pd.DataFrame:
    """One row per (source, split, light, category) with the module docstring's columns
    (light "any" unless `by_light` gives the distance in metres)."""
    loaded = load_run(run)
    rs = run_samples(loaded, clips_root)
    clips, builder, split, labels = rs.clips, rs.builder, rs.split, rs.labels
    motion = SampleBuilder(clips, cameras=(), load_images=False, labels=labels, pad_history=True)
    keys = index_samples(clips, 5, history=0)
    speed, wp = motions(motion, keys, progress=progress)
    masks = categories(speed, wp)
    light = [LIGHTS[red_light(clips[k.clip], k.frame, by_light)] if by_light is not None else "any" for k in keys]
    group = np.array([f"{clip_source(clips[k.clip])}\t{split[k.clip]}\t{lt}" for k, lt in zip(keys, light,
                                                                                             strict=True)])
    rows, jobs = [], []
    for g in sorted(set(group)):
        for cat in CATEGORIES:
            idx = np.flatnonzero((group == g) & masks[cat])
            if len(idx):
                jobs.append((g, cat, idx[np.linspace(0, len(idx) - 1, min(per_group, len(idx))).astype(int)]))
    bar = tqdm(total=sum(len(j[2]) for j in jobs), desc="plans", unit="sample", disable=not progress)
    for g, cat, idx in jobs:
        plans, first, head = [], [], []
        for i in idx:
            sample = builder(keys[i])
            batch = loaded.processor([sample], targets=False)
            with torch.no_grad():
                pred = loaded.model.predict(batch)[0]
                plans.append(np.asarray(pred.waypoints, float))
                head.append(pred.speed)
                if cat in RATIOS:
                    first.append(first_token(loaded.model, loaded.processor, sample))
            bar.update(1)
        plan = np.stack(plans)
        got = categories(speed[idx], plan)[cat]
        if cat == "turn":  # the same side, not any side
            got &= np.sign(plan[:, -1, 1]) == np.sign(wp[idx, -1, 1])
        cv = np.maximum(speed[idx] * 0.5 * wp.shape[1], 1e-6)
        source, sp, lt = g.split("\t")
        rows.append({"source": source, "split": sp, "light": lt, "category": cat, "samples": len(idx),
                     "reproduced_%": round(100 * float(got.mean()), 1),
                     "label/cv": round(float((wp[idx, -1, 0] / cv).mean()), 2) if cat in MOVING else None,
                     "plan/cv": round(float((plan[:, -1, 0] / cv).mean()), 2) if cat in MOVING else None,
                     **_first_columns(first, wp[idx], speed[idx], loaded.model),
                     **_speed_columns(head, wp[idx], speed[idx], loaded.model.cfg.actions.dt, cat)})
    bar.close()
    return pd.DataFrame(rows, columns=COLUMNS)


def first_token(model: torch.nn.Module, processor: Any, sample: dict[str, Any]) -> float | None:
    """The expected x (metres) of the first waypoint `model` generates for `sample`, read
    teacher-forced (labels in, CoT placeholder); None for the codes world."""
    if model.world.generates:  # the codes world: the trajectory reads the generated codes
        return None
    # the feature targets enter only the loss, never the input
    s = {**sample, "cot": None, "world_target": model.world.fake_target()}
    with torch.no_grad():
        logits = model(processor([s], targets=True)).traj_logits[0, 0]  # [K] over the action block
    xy = model.actions.coordinates()
    x_tokens = np.ones(len(xy), bool) if model.actions.cfg.scheme == "grid" else xy[:, 0] == 0
    p = logits[torch.from_numpy(x_tokens)].softmax(-1).numpy()
    return float((p * xy[x_tokens, 0 if model.actions.cfg.scheme == "grid" else 1]).sum())


def _first_columns(first: list[float | None], labels: np.ndarray, speed: np.ndarray,
                   model: torch.nn.Module) -> dict[str, float | None]:
    if not first or any(v is None for v in first):
        return {"first label/cv": None, "first tf/cv": None}
    a = model.actions.cfg
    k = a.waypoints - 1 if a.order == "far_first" else 0  # the waypoint generated first
    cv = np.maximum(speed * a.dt * (k + 1), 1e-6)
    return {"first label/cv": round(float((labels[:, k, 0] / cv).mean()), 2),
            "first tf/cv": round(float((np.array(first) / cv).mean()), 2)}


def _speed_columns(head: list[float | None], labels: np.ndarray, speed: np.ndarray, dt: float,
                   cat: str) -> dict[str, float | None]:
    if cat not in MOVING or any(v is None for v in head):
        return {"label v/v0": None, "head v/v0": None}
    v0 = np.maximum(speed, 1e-6)
    label = plan_speed(torch.from_numpy(labels).float(), dt).numpy()
    return {"label v/v0": round(float((label / v0).mean()), 2), "head v/v0": round(float((np.array(head) / v0).mean()), 2)}


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deepsight.drive.manoeuvres", description=__doc__.split("\n\n")[0])
    p.add_argument("run", help="a run folder or .ckpt (deepsight.model.load_run)")
    p.add_argument("clips", nargs="?", default=None, help="a clips folder (default: the run's data.clips)")
    p.add_argument("--per-group", type=int, default=40, help="samples per (source, split, category)")
    p.add_argument("--by-light", type=float, default=None, metavar="M",
                   help="also split by the ego's traffic light within M m: red, green, none")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--csv", type=Path, default=None, help="also write the table here")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    show(manoeuvre_table(a.run, a.clips, a.per_group, by_light=a.by_light), a.csv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
