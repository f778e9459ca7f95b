"""Open-loop trajectory errors.

Per-timestep L2 is the primitive; the two nuScenes conventions differ only in how they
summarise it (reference/bench2drive.md): ST-P3/VAD report the mean over the first 2N
waypoints at N s (cumulative), UniAD the value at the timestep itself. Always say which.

Collision rate: the ego box placed on each planned waypoint (heading along the plan)
against the recorded boxes of the other agents at that future time, in the current ego
frame. ST-P3/VAD: vehicles and pedestrians, the mean over the first 2N steps, steps where
the ground-truth ego box itself collides left out. UniAD: vehicles only, the value at the
step, over all samples. The ego box is the annotated ego's (Bench2Drive's boxes[0]; a
nuScenes scene's is the protocol's 4.084 x 1.85 m, its centre 0.5 m ahead of the pose:
`FutureBoxes.ego_offset`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deepsight.geometry import box_corners, rects_overlap

VEHICLE, WALKER, OTHER = 0, 1, 2  # agent classes of FutureBoxes.kinds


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


@dataclass(frozen=True)
class FutureBoxes:
    """The other agents at each future waypoint time of one sample, in its current ego
    frame: corners [K_t, 4, 2] and kinds [K_t] (VEHICLE / WALKER / OTHER) per step, and
    the ego's own length and width, and how far ahead of the waypoint the ego box's centre
    lies (0: on it; nuScenes' protocol: 0.5 m)."""

    corners: tuple[np.ndarray, ...]
    kinds: tuple[np.ndarray, ...]
    ego_size: tuple[float, float]
    ego_offset: float = 0.0


def ego_boxes(traj: np.ndarray, length: float, width: float, offset: float = 0.0) -> list[np.ndarray]:
    """The ego box [4, 2] at each waypoint of traj [T, 2], heading along the segment that
    reaches it (at rest: the previous heading; the start heads along +x), its centre
    `offset` metres ahead of the waypoint along that heading."""
    out, prev, heading = [], np.zeros(2), 0.0
    for p in np.asarray(traj, dtype=np.float64):
        d = p - prev
        if np.hypot(*d) > 1e-3:
            heading = float(np.arctan2(d[1], d[0]))
        cx, cy = p[0] + offset * np.cos(heading), p[1] + offset * np.sin(heading)
        out.append(box_corners(float(cx), float(cy), heading, length, width))
        prev = p
    return out


def collision_steps(traj: np.ndarray, boxes: FutureBoxes, kinds: tuple[int, ...]) -> np.ndarray:
    """[T] bool: does the ego box on waypoint t overlap an agent of `kinds` at step t."""
    hits = []
    for ego, corners, k in zip(ego_boxes(traj, *boxes.ego_size, boxes.ego_offset), boxes.corners, boxes.kinds, strict=True):
        hits.append(any(rects_overlap(ego, c) for c, kind in zip(corners, k, strict=True) if int(kind) in kinds))
    return np.array(hits, dtype=bool)


def collision_flags(pred: np.ndarray, gt: np.ndarray, boxes: list[FutureBoxes]) -> np.ndarray:
    """[N, 3, T] bool per sample and step: the plan hits a vehicle (UniAD's count), the plan
    hits a vehicle or walker (ST-P3's), the ground truth itself hits one (ST-P3 leaves those
    steps out). pred, gt [N, T, 2]. Per sample, so shards of a validation set concatenate."""
    return np.stack([np.stack([collision_steps(p, b, (VEHICLE,)), collision_steps(p, b, (VEHICLE, WALKER)),
                               collision_steps(g, b, (VEHICLE, WALKER))])
                     for p, g, b in zip(pred, gt, boxes, strict=True)]).reshape(len(pred), 3, -1)


def rates_from_flags(flags: np.ndarray, dt: float = 0.5) -> dict[str, float]:
    """`col_<t>` (UniAD: vehicles, at step t, all samples) and `col_stp3_<t>` (ST-P3:
    vehicles and walkers, mean over the first steps up to t, steps where the ground truth
    collides left out), t = 0.5 s .. T * dt, in 0..1; `col_gt_steps` counts the left-out
    steps. flags [N, 3, T] from `collision_flags`."""
    uniad, stp3, gt_hit = (np.asarray(flags[:, i], dtype=bool) for i in range(3))
    out: dict[str, float] = {"col_gt_steps": float(gt_hit.sum())}
    for k in range(1, uniad.shape[1] + 1):
        t = f"{k * dt:g}s"
        out[f"col_{t}"] = float(uniad[:, k - 1].mean())
        keep = ~gt_hit[:, :k]
        out[f"col_stp3_{t}"] = float(stp3[:, :k][keep].mean()) if keep.any() else float("nan")
    return out


def collision_rates(pred: np.ndarray, gt: np.ndarray, boxes: list[FutureBoxes], dt: float = 0.5) -> dict[str, float]:
    """`rates_from_flags` of `collision_flags`: both conventions over the samples given."""
    return rates_from_flags(collision_flags(pred, gt, boxes), dt)
