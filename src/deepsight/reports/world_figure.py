"""The paper's world-prediction figure: predicted against target latent features over the
future frames of one validation sample, as a PCA picture per frame.

    python -m deepsight.reports.world_figure RUN [--sample K] [--out reports/world_prediction.png]

RUN is a trained `world=dinov3` (features) run folder or .ckpt. The sample is the K-th
sample of the run's first validation clip (the data module's clip split), built by the
training code with the cached target features (nothing is encoded again; a missing cache
is an error naming the prepare command). One PCA, fitted on the target and predicted
tokens of all frames together, maps each token's feature to RGB, so colours compare across
frames and rows: row 1 the frozen encoder's targets, row 2 the model's predictions; the
caption gives each frame's cosine similarity between the two.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from omegaconf import OmegaConf

from deepsight.atomic import atomic_path


def pca_rgb(tokens: np.ndarray) -> np.ndarray:
    """[N, D] features -> [N, 3] in 0..1: the first three principal components, each
    scaled by its 1st-99th percentile range over all N."""
    x = tokens - tokens.mean(0, keepdims=True)
    _, _, vt = np.linalg.svd(x, full_matrices=False)
    proj = x @ vt[:3].T  # [N, 3]
    lo, hi = np.percentile(proj, 1, axis=0), np.percentile(proj, 99, axis=0)
    return np.clip((proj - lo) / np.maximum(hi - lo, 1e-9), 0.0, 1.0)


def _grid(t: int) -> tuple[int, int]:
    """The patch grid of T tokens: a square, else a square after a leading CLS token."""
    for lead in (0, 1):
        side = math.isqrt(t - lead)
        if side * side == t - lead:
            return lead, side
    raise ValueError(f"{t} target tokens per frame are no square patch grid (with or without a CLS token)")


def world_sample(run: str | Path, sample: int = 0) -> dict[str, Any]:
    """{target, pred: [F, T, D] arrays, cosine: [F], clip, frame} of one validation sample."""
    from deepsight.data.clips import find_clips, select_listed
    from deepsight.data.config import DataConfig
    from deepsight.data.datamodule import select_keys, split_clips
    from deepsight.data.samples import SampleBuilder, SampleKey
    from deepsight.model.run import load_run
    from deepsight.targets import build_world_targets

    loaded = load_run(run)
    if not loaded.results or "config" not in loaded.results:
        raise ValueError(f"{run}: no results.json with the run's config (a finished run folder is needed)")
    cfg = OmegaConf.create(loaded.results["config"])
    if cfg.world.mode != "features":
        raise ValueError(f"{run}: world.mode is {cfg.world.mode!r}; the figure needs latent features (world=dinov3)")
    data = DataConfig.from_cfg(cfg.data)
    scan = find_clips(data.clips, fmt=data.format)
    clips = (select_listed(scan, data.split_file)[0] if data.split_file else scan).clips  # the run's clips
    _, val = split_clips(clips, data.val_fraction)
    if not val:
        raise ValueError(f"{run}: its clips in {data.clips} give no validation clip")
    clip = clips[val[0]]
    keys = [k for k in select_keys([clip], data.stride, pad_history=data.pad_history)[0]]
    if not 0 <= sample < len(keys):
        raise ValueError(f"--sample {sample}: {clip.path.name} has {len(keys)} samples")
    key = SampleKey(val[0], keys[sample].frame)
    targets = build_world_targets(cfg.world, theta_offset=data.theta_offset, progress=False, require=True,
                                  clip_format=data.format)
    targets.prepare([(clip, key.frame)], progress=False, require=True)
    # the CoT span teacher-forced closed (a simple frame): the figure is about the world queries
    builder = SampleBuilder(clips, data.cameras, data.history_camera, world_targets=targets,
                            cot_enabled=bool(cfg.cot.enabled), theta_offset=data.theta_offset, labels=data.labels,
                            pad_history=data.pad_history)
    batch = loaded.processor([builder(key)], targets=True)
    with torch.no_grad():
        out = loaded.model(batch)
    target = batch.world_target[0].float().numpy()  # [F, T, D]
    pred = out.world_pred[0].float().numpy()
    cos = (target * pred).sum(-1) / np.maximum(np.linalg.norm(target, axis=-1) * np.linalg.norm(pred, axis=-1), 1e-9)
    return {"target": target, "pred": pred, "cosine": cos.mean(-1), "clip": clip.path.name, "frame": key.frame}


def world_prediction_figure(run: str | Path, out: str | Path, sample: int = 0) -> Path:
    s = world_sample(run, sample)
    f, t, d = s["target"].shape
    lead, side = _grid(t)
    rgb = pca_rgb(np.concatenate([s["target"].reshape(-1, d), s["pred"].reshape(-1, d)]))
    rgb = rgb.reshape(2, f, t, 3)[:, :, lead:].reshape(2, f, side, side, 3)
    fig = Figure(figsize=(2 * f, 4.4), dpi=100)
    FigureCanvasAgg(fig)
    axes = np.atleast_2d(fig.subplots(2, f))
    for j in range(f):
        for i, name in enumerate(("target", "predicted")):
            ax = axes[i, j] if f > 1 else axes[i, 0]
            ax.imshow(rgb[i, j], interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if j == 0:
                ax.set_ylabel(name, fontsize=8)
        (axes[0, j] if f > 1 else axes[0, 0]).set_title(f"frame {j + 1}: cos {s['cosine'][j]:.2f}", fontsize=8)
    fig.suptitle(f"world prediction, {s['clip']} frame {s['frame']} (PCA of the target and predicted features)",
                 fontsize=8)
    fig.tight_layout()
    out = Path(out)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", metadata={"Software": None})
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deepsight.reports.world_figure",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("run", help="a trained world=dinov3 run folder or .ckpt")
    parser.add_argument("--sample", type=int, default=0, help="which sample of the first validation clip")
    parser.add_argument("--out", default="reports/world_prediction.png")
    args = parser.parse_args(argv)
    try:
        print(world_prediction_figure(args.run, args.out, args.sample))
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
