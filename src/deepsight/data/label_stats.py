"""What the trajectory labels teach: per clip source and scenario type, how often a label
asks for something a copycat (constant velocity at the current speed) would not do.

    python -m deepsight.data.label_stats [CLIPS] [--labels expert_plan|future] [--csv FILE]

A policy cloned from these labels can only learn a hazard response that the labels show.
For every sample (every `--stride` frames) it counts, among moving samples (>= 2 m/s):
`brake` (the 2 s label ends short of 0.8 x constant velocity's endpoint), `hard_brake`
(short of 0.5 x), `turn` (the endpoint more than 1 m to a side) and `swerve` (a turn while
the route runs straight on: its far command point, ~50 m ahead, within `STRAIGHT` of the
heading; leaving the lane to pass an obstacle or make room, not a junction turn or a
bend); among samples at rest: `pull_away` (the label ends more than 2 m
ahead). Among samples at speed (>= 6 m/s, `fast`): `close` (an annotated agent in the ego
lane within a 2 s headway: the hazard head's label at `data.hazard_headway_s=2`) and `close_brake` (close, and the
label brakes): how often the data shows the ego fast and close behind an agent, the state
a learner that closes in too fast must recover from. The source is read from each clip's
meta.json: `dagger` (a trained run drove, `driver`), `dart` (noise on the executed
control) or `clean` (the expert drove). Clips that cannot be read are counted and named.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from deepsight.atomic import write_text_atomic
from deepsight.cache import CacheError, stable_hash
from deepsight.conventions import STEP, WAYPOINTS
from deepsight.data.balance import motions
from deepsight.data.clips import FORMATS, Clip, ClipError, clips_fingerprint, find_clips
from deepsight.data.datamodule import scenario_of
from deepsight.data.samples import LABELS, SampleBuilder, SampleKey, index_samples
from deepsight.data.scene_facts import HAZARDS, hazards
from deepsight.geometry import to_ego

MOVING = 2.0  # m/s
REST = 0.5  # m/s, as data.balance's standstill
FAST = 6.0  # m/s: where 15 m ahead is under 2.5 s
HEADWAY_S = 2.0  # s: `close` reaches max(15 m, HEADWAY_S x speed)
COUNTS = ("samples", "moving", "brake", "hard_brake", "turn", "swerve", "rest", "pull_away",
          "fast", "close", "close_brake")
STRAIGHT = 0.15  # |lateral / ahead| of the far command point on a route that runs straight on (~8.5 deg)


def clip_source(clip: Clip) -> str:
    """dagger | dart | clean, from the clip's meta.json."""
    if clip.meta.get("driver"):
        return "dagger"
    return "dart" if (clip.meta.get("noise") or {}).get("enabled") else "clean"


def label_masks(speed: np.ndarray, waypoints: np.ndarray, dt: float = 0.5,
                far: np.ndarray | None = None, ahead: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The module docstring's categories as boolean masks [N], from speeds [N], labels (or
    plans) [N, T, 2], for `swerve` the far command points [N, 2] in the ego frame (without
    them no sample is a swerve) and for `close` whether an agent is in the lane within the
    headway [N] (without it none is close); `moving`, `rest` and `fast` are the bases of the
    shares."""
    speed, wp = np.asarray(speed, float), np.asarray(waypoints, float).reshape(len(speed), -1, 2)
    straight = np.zeros(len(speed), bool)
    if far is not None:
        far = np.asarray(far, float).reshape(len(speed), 2)
        straight = (far[:, 0] > 10.0) & (np.abs(far[:, 1]) < STRAIGHT * far[:, 0])
    cv_end = speed * dt * wp.shape[1]
    end_x, end_y = wp[:, -1, 0], wp[:, -1, 1]
    moving, rest, fast = speed >= MOVING, speed < REST, speed >= FAST
    brake = moving & (end_x < 0.8 * cv_end)
    close = fast & (np.zeros(len(speed), bool) if ahead is None else np.asarray(ahead, bool).reshape(len(speed)))
    return {"moving": moving, "brake": brake, "hard_brake": moving & (end_x < 0.5 * cv_end),
            "turn": moving & (np.abs(end_y) > 1.0), "swerve": moving & (np.abs(end_y) > 1.0) & straight,
            "rest": rest, "pull_away": rest & (end_x > 2.0), "fast": fast, "close": close, "close_brake": close & brake}


def far_points(builder: SampleBuilder, keys: Sequence[SampleKey]) -> np.ndarray:
    """The far command point [N, 2] of each key in its ego frame (anno `x/y_command_far`)."""
    out = np.zeros((len(keys), 2))
    for i, k in enumerate(keys):
        clip = builder.clips[k.clip]
        a = clip.anno(k.frame)
        try:
            far = np.array([[float(a["x_command_far"]), float(a["y_command_far"])]])
        except KeyError as e:
            raise ClipError(f"{clip.path}/anno/{k.frame:05d}.json.gz: missing key {e}") from e
        out[i] = to_ego(far, *builder.pose(clip, k.frame))[0]
    return out


def agents_close(clips: Sequence[Clip], keys: Sequence[SampleKey], speed: np.ndarray) -> np.ndarray:
    """The hazard head's `agent_ahead` label at a HEADWAY_S headway (`scene_facts.hazards`,
    as `data.hazard_headway_s=2` trains it) [N], for the keys at FAST speed (the others are
    False: at most 15 m there, and `close` counts only fast samples)."""
    out = np.zeros(len(keys), bool)
    col = HAZARDS.index("agent_ahead")
    for i, (k, s) in enumerate(zip(keys, speed, strict=True)):
        if s >= FAST:
            clip = clips[k.clip]
            try:
                out[i] = hazards(clip, k.frame, HEADWAY_S)[col] > 0.5
            except (KeyError, IndexError, TypeError) as e:  # as SampleBuilder's hazard labels
                raise ClipError(f"{clip.path}/anno/{k.frame:05d}.json.gz: bounding_boxes lack {e} "
                                "(`close` needs the ego box first, location, rotation)") from e
    return out


def dense_keys(clips: Sequence[Clip], stride: int, category: str = "brake", labels: str = "expert_plan",
               pad_history: bool = True, progress: bool = True, cache: Path | None = None,
               keep: Callable[[Clip, int], bool] | None = None) -> list[SampleKey]:
    """The frames between the every-`stride` samples whose label falls in `category` (e.g.
    every braking frame, not every fifth): a rare response gets all the distinct states the
    clips recorded of it instead of one in `stride`. Finding them reads every frame's
    annotation, so with `cache` (a folder) the frames are kept in a JSON file keyed by the
    clips' fingerprint and the arguments, and read back by the next run. `keep` leaves
    frames out before anything is read (e.g. samples that need a bad frame)."""
    path = None
    if cache is not None:
        left_out = [] if keep is None else [[clips[k.clip].name, k.frame] for k in _candidates(clips, stride, pad_history)
                                            if not keep(clips[k.clip], k.frame)]
        key = stable_hash({"clips": clips_fingerprint(list(clips)), "stride": stride, "category": category,
                           "labels": labels, "pad_history": pad_history, "moving_m_s": MOVING,
                           # the thresholds that define the category (brake's key predates this)
                           **({"straight": STRAIGHT} if category == "swerve" else {}),
                           **({"left_out": left_out} if left_out else {})})
        path = Path(cache) / f"dense-{category}-{key}.json"
        if path.is_file():
            try:
                frames = json.loads(path.read_text())
                index = {c.name: i for i, c in enumerate(clips)}
                return [SampleKey(index[name], int(f)) for name, f in frames]
            except (ValueError, KeyError, TypeError) as e:
                raise CacheError(f"{path}: unreadable dense-key cache ({e!r}); delete it to recompute") from e
    found = _dense_keys(clips, stride, category, labels, pad_history, progress, keep)
    if path is not None:
        write_text_atomic(path, json.dumps([[clips[k.clip].name, k.frame] for k in found]))
    return found


def _candidates(clips: Sequence[Clip], stride: int, pad_history: bool) -> list[SampleKey]:
    """The frames between the every-`stride` samples."""
    return [k for k in index_samples(clips, 1, history=0 if pad_history else WAYPOINTS * STEP)
            if (k.frame - (0 if pad_history else WAYPOINTS * STEP)) % stride]


def _dense_keys(clips: Sequence[Clip], stride: int, category: str, labels: str, pad_history: bool,
                progress: bool, keep: Callable[[Clip, int], bool] | None = None) -> list[SampleKey]:
    builder = SampleBuilder(clips, cameras=(), load_images=False, labels=labels, pad_history=pad_history)
    keys = [k for k in _candidates(clips, stride, pad_history) if keep is None or keep(clips[k.clip], k.frame)]
    speed, wp = motions(builder, keys, progress=progress)
    mask = label_masks(speed, wp, far=far_points(builder, keys) if category == "swerve" else None)[category]
    return [k for k, m in zip(keys, mask, strict=True) if m]


def label_counts(speed: np.ndarray, waypoints: np.ndarray, dt: float = 0.5,
                 far: np.ndarray | None = None, ahead: np.ndarray | None = None) -> dict[str, int]:
    """The module docstring's counts from speeds [N], labels [N, T, 2], far points [N, 2]
    and agents within the headway [N]."""
    masks = label_masks(speed, waypoints, dt, far, ahead)
    return {"samples": len(speed), **{k: int(m.sum()) for k, m in masks.items()}}


def label_table(clips: Sequence[Clip], labels: str = "expert_plan", stride: int = 5,
                progress: bool = True) -> pd.DataFrame:
    """One row per (source, scenario) with `COUNTS` and the number of clips."""
    builder = SampleBuilder(clips, cameras=(), load_images=False, labels=labels, pad_history=True)
    keys = index_samples(clips, stride, history=0)
    speed, wp = motions(builder, keys, progress=progress)
    far = far_points(builder, keys)
    ahead = agents_close(clips, keys, speed)
    groups = np.array([f"{clip_source(clips[k.clip])}\t{scenario_of(clips[k.clip])}" for k in keys])
    rows = []
    for g in sorted(set(groups)):
        source, scenario = g.split("\t")
        sel = groups == g
        n_clips = sum(1 for c in clips if clip_source(c) == source and scenario_of(c) == scenario)
        rows.append({"source": source, "scenario": scenario, "clips": n_clips, **label_counts(speed[sel], wp[sel], far=far[sel], ahead=ahead[sel])})
    return pd.DataFrame(rows, columns=["source", "scenario", "clips", *COUNTS])


def summarise(table: pd.DataFrame) -> pd.DataFrame:
    """Totals per source, with the shares that matter: brake, turn and swerve per moving sample,
    pull-away per sample at rest, close per fast sample and close_brake per close one (in %)."""
    tot = table.groupby("source")[["clips", *COUNTS]].sum()
    for k, base in (("brake", "moving"), ("hard_brake", "moving"), ("turn", "moving"), ("swerve", "moving"),
                    ("pull_away", "rest"), ("close", "fast"), ("close_brake", "close")):
        tot[f"{k}_%"] = (100 * tot[k] / tot[base].where(tot[base] > 0)).round(1)
    return tot


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deepsight.data.label_stats", description=__doc__.split("\n\n")[0])
    p.add_argument("clips", nargs="?", default="data/clips/embedded", help="a clips folder (Bench2Drive layout)")
    p.add_argument("--labels", choices=LABELS, default="expert_plan", help="as data.labels")
    p.add_argument("--stride", type=int, default=5, help="frames between samples (as data.stride)")
    p.add_argument("--csv", type=Path, default=None, help="also write the per-scenario table here")
    p.add_argument("--format", choices=FORMATS, default="embedded", help="as data.format (bench2drive: a downloaded set)")
    a = p.parse_args(argv)
    scan = find_clips(Path(a.clips), fmt=a.format)
    for path, why in scan.rejected:
        print(f"rejected {path}: {why}")
    if not scan.clips:
        print(f"{a.clips}: no readable clip ({len(scan.rejected)} rejected)")
        return 1
    table = label_table(scan.clips, a.labels, a.stride)
    show(table, a.csv, "", summarise(table).to_string(), f"{len(scan.clips)} clips read, {len(scan.rejected)} rejected")
    return 0


def show(table: pd.DataFrame, csv: Path | None, *after: str) -> None:
    """Print the table in full (and the lines `after`), and write it to `csv` if given."""
    with pd.option_context("display.width", 200, "display.max_rows", 500):
        print(table.to_string(index=False))
    for line in after:
        print(line)
    if csv:
        write_text_atomic(csv, table.to_csv(index=False))
        print(f"wrote {csv}")


if __name__ == "__main__":
    raise SystemExit(main())
