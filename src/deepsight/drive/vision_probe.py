"""Does the frozen vision tower's output carry what the policy must react to? A linear
probe: ridge regression from a run's front-camera tokens to a label from the annotations,
fitted on 4 of 5 clips and scored on the fifth (split by clip: neighbouring frames are
near copies), as balanced accuracy. `--target agent`: "an agent (vehicle, walker or
static prop) in the ego lane within --ahead m"; `--target light`: "the light that governs
the ego, within --ahead m, is red (not green)", on the frames that have one (the others
are counted as skipped).

    python -m deepsight.drive.vision_probe RUN [CLIPS] [--target agent|light] [--ahead 15] [--max-clips 200]

High held-out accuracy with a policy that still ignores the hazard says the information
reaches the LLM and the policy does not use it; chance level (0.5) says the tower (random
and frozen for the tiny model) does not see it. The tokens are the run's own (its tower,
its image size), read from or written to the run's vision-feature cache.
"""

from __future__ import annotations

import argparse
import hashlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from deepsight.data.clips import ClipError, find_clips
from deepsight.data.samples import index_samples
from deepsight.data.scene_facts import agent_ahead, red_light
from deepsight.data.vision_cache import VisionFeatureCache
from deepsight.metrics.validation import balanced_accuracy
from deepsight.model.run import load_run

TARGETS = {"agent": agent_ahead, "light": red_light}


def probe(run: str | Path, clips_root: str | Path | None = None, ahead: float = 15.0, max_clips: int = 200,
          lam: float = 100.0, cache_dir: str | Path | None = None, progress: bool = True,
          target: str = "agent") -> dict[str, float]:
    """Fit and score the probe (module docstring): train/test balanced accuracy, the
    positive share and the sample counts (`skipped`: frames without a label)."""
    if target not in TARGETS:
        raise ValueError(f"target={target!r}: expected one of {sorted(TARGETS)}")
    label = TARGETS[target]
    loaded = load_run(run)
    cfg = loaded.results.get("config") or {}
    root = Path(clips_root or (cfg.get("data") or {}).get("clips") or "data/clips/embedded")
    fmt = str((cfg.get("data") or {}).get("format") or "embedded")  # read as the run read them
    clips = sorted(find_clips(root, fmt=fmt).clips, key=lambda c: hashlib.sha1(c.name.encode()).hexdigest())[:max_clips]
    if len(clips) < 2:
        raise ValueError(f"{root}: the probe needs 2 or more clips (one to hold out), found {len(clips)}")
    inp = loaded.inputs
    cams = list(inp["cameras"])
    cache = VisionFeatureCache(loaded.model, cams, str(inp["history_camera"]),
                               Path(cache_dir or Path((cfg.get("paths") or {}).get("cache", "data/cache")) / "vision"),
                               pad_history=True)
    keys = index_samples(clips, 5, history=0)
    cache.prepare(clips, keys, progress=progress)
    # a sample's embeds: each camera's tokens, then the history frames'; the front camera is first
    per_image = cache.get(clips[0], keys[0].frame).shape[0] // (len(cams) + loaded.model.cfg.model.history_frames)
    x, y, held, skipped = [], [], [], 0
    for k in keys:
        c = clips[k.clip]
        try:
            v = label(c, k.frame, ahead)
        except (KeyError, IndexError, TypeError, ValueError) as e:
            raise ClipError(f"{c.path}/anno/{k.frame:05d}.json.gz: cannot read the {target!r} label ({e!r})") from e
        if v is None:
            skipped += 1
            continue
        with torch.no_grad():
            x.append(cache.get(c, k.frame)[:per_image].reshape(-1).numpy())
        y.append(v)
        held.append(k.clip % 5 == 0)
    if not x:
        raise ValueError(f"{root}: no frame of {len(clips)} clips has a {target!r} label within {ahead:g} m")
    X, Y, test = np.stack(x).astype(np.float64), np.array(y), np.array(held)
    mu, sd = X[~test].mean(0), X[~test].std(0) + 1e-6
    X = (X - mu) / sd
    w = np.linalg.solve(X[~test].T @ X[~test] + lam * np.eye(X.shape[1]), X[~test].T @ (2.0 * Y[~test] - 1.0))
    return {"train_balanced_accuracy": balanced_accuracy(X[~test] @ w, Y[~test]),
            "test_balanced_accuracy": balanced_accuracy(X[test] @ w, Y[test]),
            "positive_share": float(Y.mean()), "train_samples": int((~test).sum()), "test_samples": int(test.sum()),
            "clips": len(clips), "ahead_m": ahead, "target": target, "skipped": skipped}


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deepsight.drive.vision_probe", description=__doc__.split("\n\n")[0])
    p.add_argument("run", help="a run folder or .ckpt (deepsight.model.load_run)")
    p.add_argument("clips", nargs="?", default=None, help="a clips folder (default: the run's data.clips)")
    p.add_argument("--target", choices=sorted(TARGETS), default="agent", help="what the probe tells apart")
    p.add_argument("--ahead", type=float, default=15.0, help="metres ahead that count as close")
    p.add_argument("--max-clips", type=int, default=200, help="clips read (a fixed hash order)")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    r = probe(a.run, a.clips, a.ahead, a.max_clips, target=a.target)
    what = (f"agent in the ego lane within {r['ahead_m']:g} m" if a.target == "agent"
            else f"the ego's light within {r['ahead_m']:g} m red (not green)")
    print(f"{what}: {100 * r['positive_share']:.1f} % of {r['train_samples'] + r['test_samples']} front images "
          f"from {r['clips']} clips ({r['skipped']} frames without that label skipped); ridge probe balanced "
          f"accuracy {r['train_balanced_accuracy']:.3f} on the fitted clips, {r['test_balanced_accuracy']:.3f} "
          f"on {r['test_samples']} held-out ones (0.5 = chance)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
