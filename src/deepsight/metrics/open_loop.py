"""Open-loop trajectory errors.

Per-timestep L2 is the primitive; the two nuScenes conventions differ only in how they
summarise it (reference/bench2drive.md): ST-P3/VAD report the mean over the first 2N
waypoints at N s (cumulative), UniAD the value at the timestep itself. Always say which.
"""

from __future__ import annotations

import numpy as np


def l2_errors(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Euclidean error per waypoint: pred, gt [N, T, 2] -> [N, T]."""
    pred, gt = np.asarray(pred, dtype=np.float64), np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape:
        raise ValueError(f"prediction shape {pred.shape} != ground truth shape {gt.shape}")
    return np.linalg.norm(pred - gt, axis=-1)


def l2_at(errors: np.ndarray, step: int, convention: str = "stp3") -> float:
    """Mean L2 at waypoint `step` (1-based): `stp3` averages waypoints 1..step, `uniad`
    takes waypoint `step` alone."""
    if convention == "stp3":
        return float(errors[:, :step].mean())
    if convention == "uniad":
        return float(errors[:, step - 1].mean())
    raise ValueError(f"unknown L2 convention {convention!r} (stp3 | uniad)")


def manoeuvre_masks(gt: np.ndarray, speed: np.ndarray, dt: float = 0.5) -> dict[str, np.ndarray]:
    """Which samples show the manoeuvres a constant-velocity copy gets wrong, from the labels
    gt [N, T, 2] (ego frame, x forward, y right) and the current speed [N] m/s:
    `turn`: the last waypoint lies more than 1 m to either side (turns, lane changes,
    swerves); `brake`: moving (> 2 m/s) and the last waypoint short of half the distance
    constant velocity would cover. Averages over all samples hide both (most go straight on)."""
    gt, speed = np.asarray(gt, dtype=np.float64), np.asarray(speed, dtype=np.float64)
    horizon = dt * gt.shape[1]
    return {"turn": np.abs(gt[:, -1, 1]) > 1.0,
            "brake": (speed > 2.0) & (gt[:, -1, 0] < 0.5 * speed * horizon)}
