"""The open-loop validation figures as a torchmetrics `Metric`: correct under DDP.

Each rank adds its batches' per-sample values (`update`); `compute` gathers every rank's
samples (torchmetrics concatenates the "cat" states across processes) and summarises them
with the functions of `deepsight.metrics.open_loop`, so one process and many give the same
figures over the same samples. What it reports (keys without the `val/` prefix):

- `l2_<t>` (UniAD: the error at t) and `l2_stp3_<t>` (ST-P3: the mean up to t), t = 0.5 s
  .. the last waypoint (2 s for 4 waypoints, 3 s for nuScenes' 6); `l2_avg`, `l2_cv_avg`
  (constant velocity) and `l2_ratio_to_cv`; with a 3 s horizon also the published tables'
  "Avg." (the mean of the 1, 2 and 3 s values): `l2_avg_3s`, `l2_stp3_avg_3s`,
  `col_avg_3s`, `col_stp3_avg_3s`;
- per manoeuvre (`turn`, `brake`: `manoeuvre_masks`): `<m>_samples`, `l2_<m>` and its ratio;
- collision rates in both conventions when every sample carries its agents' boxes;
- `decode_failures` and `samples`.
"""

from __future__ import annotations

import numpy as np
import torch
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

from deepsight.metrics.open_loop import l2_at, manoeuvre_masks, rates_from_flags

HORIZONS = ("0.5s", "1s", "1.5s", "2s")  # the 4 waypoints' times (0.5 s apart)
TABLE_HORIZONS = ("1s", "2s", "3s")  # nuScenes tables' columns; their "Avg." is the mean of these


def horizons(waypoints: int, dt: float = 0.5) -> list[str]:
    """The key suffix of each waypoint's time: 0.5s, 1s, .. (HORIZONS for 4 waypoints)."""
    return [f"{k * dt:g}s" for k in range(1, waypoints + 1)]


def _cat(state: list[torch.Tensor] | torch.Tensor) -> np.ndarray | None:
    """A "cat" state as one array: a list of batches here, one tensor once gathered."""
    if isinstance(state, list) and not state:
        return None
    return dim_zero_cat(state).cpu().numpy()


class OpenLoopValidation(Metric):
    """Per-sample L2 of the plan and of constant velocity, labels, speeds, decode failures
    and collision flags; `compute()` -> {figure name: float}."""

    full_state_update = False

    def __init__(self, dt: float = 0.5) -> None:
        super().__init__()
        self.dt = dt
        for name in ("l2", "l2_cv", "gt", "speed", "flags"):
            self.add_state(name, default=[], dist_reduce_fx="cat")
        self.add_state("failures", default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("unboxed", default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, l2: np.ndarray, l2_cv: np.ndarray, gt: np.ndarray, speed: np.ndarray, failures: int,
               flags: np.ndarray | None) -> None:
        """One batch: l2, l2_cv [B, T]; gt [B, T, 2]; speed [B]; flags [B, 3, T]
        (`open_loop.collision_flags`) or None when the batch has no agents' boxes."""
        for name, value in (("l2", l2), ("l2_cv", l2_cv), ("gt", gt), ("speed", speed)):
            getattr(self, name).append(torch.as_tensor(np.asarray(value, dtype=np.float64), device=self.device))
        self.failures += failures
        if flags is None:
            self.unboxed += len(l2)
        else:
            self.flags.append(torch.as_tensor(np.asarray(flags, dtype=np.uint8), device=self.device))  # gloo: no bool

    def compute(self) -> dict[str, float]:
        l2 = _cat(self.l2)  # [N, T]: the error at 0.5, 1.0, .. T x 0.5 s
        cv = _cat(self.l2_cv)
        out: dict[str, float] = {}
        for i, t in enumerate(horizons(l2.shape[1], self.dt)):  # both nuScenes conventions (metrics.open_loop)
            out[f"l2_{t}"] = l2_at(l2, i + 1, "uniad")
            out[f"l2_stp3_{t}"] = l2_at(l2, i + 1, "stp3")
        out["l2_avg"] = float(l2.mean())
        out["l2_cv_avg"] = float(cv.mean())
        out["l2_ratio_to_cv"] = float(l2.mean() / max(cv.mean(), 1e-6))
        # the manoeuvres closed loop hinges on, where the all-sample average hides them
        masks = manoeuvre_masks(_cat(self.gt), _cat(self.speed))
        for name, mask in masks.items():
            out[f"{name}_samples"] = float(mask.sum())
            if mask.any():
                out[f"l2_{name}"] = float(l2[mask].mean())
                out[f"l2_{name}_ratio_to_cv"] = float(l2[mask].mean() / max(cv[mask].mean(), 1e-6))
        flags = _cat(self.flags)  # None: no batch had boxes
        if flags is not None and float(self.unboxed) == 0:  # every sample has its agents' boxes
            out.update(rates_from_flags(flags.astype(bool), dt=self.dt))
        for prefix in ("l2_", "l2_stp3_", "col_", "col_stp3_"):  # the tables' "Avg." where 3 s is reached
            if all(f"{prefix}{t}" in out for t in TABLE_HORIZONS):
                out[f"{prefix}avg_3s"] = float(np.mean([out[f"{prefix}{t}"] for t in TABLE_HORIZONS]))
        out["decode_failures"] = float(self.failures)
        out["samples"] = float(len(l2))
        return out


def balanced_accuracy(score: np.ndarray, y: np.ndarray) -> float:
    """Mean of the true-positive and true-negative rates of `score > 0` (nan without both
    classes): rare positives make plain accuracy flatter a detector that never fires."""
    y = np.asarray(y, bool)
    if y.all() or not y.any():
        return float("nan")
    return 0.5 * float((score[y] > 0).mean() + (score[~y] <= 0).mean())


class HazardValidation(Metric):
    """The hazard head's logits and flags [B, H]; `compute()` -> {flag name: balanced
    accuracy at p = 0.5} over every rank's samples."""

    full_state_update = False

    def __init__(self, names: tuple[str, ...]) -> None:
        super().__init__()
        self.names = names
        for name in ("logits", "flags"):
            self.add_state(name, default=[], dist_reduce_fx="cat")

    def update(self, logits: torch.Tensor, flags: torch.Tensor) -> None:
        self.logits.append(logits.detach().float())
        self.flags.append(flags.detach().float())

    def compute(self) -> dict[str, float]:
        logits, flags = _cat(self.logits), _cat(self.flags) > 0.5
        return {n: balanced_accuracy(logits[:, i], flags[:, i]) for i, n in enumerate(self.names)}
