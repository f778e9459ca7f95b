"""Sample weights against behaviour cloning's inertia (Codevilla et al., ICCV 2019) and
copycat shortcuts (Wen et al., "Keyframe-Focused Visual Imitation Learning", ICML 2021).

At rest, the recorded data mostly shows waiting (red lights, queues, blocked lanes): on
the embedded world's clips about 85 % of standstill samples hold still and 15 % pull away,
so a cloned policy learns "at 0 m/s, stay at 0 m/s" and never leaves a route start.
`standstill_weights` gives the two kinds of standstill sample the same total weight
(their sum, and every moving sample's weight 1, unchanged), so the policy has to tell
from the scene whether to go; the training loader then draws samples with these weights.

`keyframe_weights` up-weights the samples a copycat gets wrong: constant velocity at the
current speed is the copycat (it only repeats the past), and a sample weighs
1 + gain x (its 2 s error / the mean error), the error capped at `cap_m`. Braking for a
hazard, pulling away and turning then count more than the many samples that go on as
before, which otherwise teach the policy to repeat its speed input.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
from tqdm import tqdm

from deepsight.conventions import constant_velocity
from deepsight.data.samples import SampleBuilder, SampleKey


@dataclass
class BalanceStats:
    samples: int
    standstill: int  # speed below `speed`
    go: int  # standstill samples whose label ends beyond `go_m` ahead
    wait: int
    go_weight: float
    wait_weight: float

    def to_dict(self) -> dict:
        return asdict(self)

    def format(self) -> str:
        return (f"standstill balance: {self.standstill} of {self.samples} samples at rest, {self.go} pull away "
                f"(weight {self.go_weight:.2f}), {self.wait} wait (weight {self.wait_weight:.2f})")


@dataclass
class KeyframeStats:
    samples: int
    gain: float
    mean_error_m: float  # constant velocity's 2 s error, capped, over the samples
    keyframes: int  # samples it misses by more than 1 m
    keyframe_weight_share: float  # their share of the total weight (their share of samples: keyframes / samples)

    def to_dict(self) -> dict:
        return asdict(self)

    def format(self) -> str:
        return (f"keyframe weights (gain {self.gain:g}): constant velocity misses {self.keyframes} of {self.samples} "
                f"samples by > 1 m at 2 s (mean error {self.mean_error_m:.2f} m); they carry "
                f"{100 * self.keyframe_weight_share:.1f} % of the weight ({100 * self.keyframes / max(self.samples, 1):.1f} "
                "% unweighted)")


def motions(builder: SampleBuilder, keys: Sequence[SampleKey], progress: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(speed [N], label waypoints [N, 4, 2]) of every key, from the annotations alone."""
    rows = [builder.motion(k) for k in tqdm(keys, desc="sample motions", unit="sample", disable=not progress,
                                              dynamic_ncols=True, mininterval=2.0)]
    return np.array([v for v, _ in rows], float), np.array([wp for _, wp in rows], float).reshape(len(rows), -1, 2)


def keyframe_weights(speed: np.ndarray, waypoints: np.ndarray, gain: float, cap_m: float = 5.0,
                     dt: float = 0.5) -> tuple[np.ndarray, KeyframeStats]:
    """Per-sample weights [N] (see the module docstring) from speeds [N] and labels [N, T, 2]."""
    if not gain >= 0:
        raise ValueError(f"data.keyframe_gain={gain}: must be >= 0 (0 = no keyframe weighting)")
    speed, wp = np.asarray(speed, float), np.asarray(waypoints, float).reshape(len(speed), -1, 2)
    cv = constant_velocity(speed, wp.shape[1], dt)  # [N, T, 2]
    err = np.minimum(np.linalg.norm(wp[:, -1] - cv[:, -1], axis=-1), cap_m)
    mean = float(err.mean()) if len(err) else 0.0
    w = 1.0 + gain * err / mean if mean > 0 else np.ones(len(err))
    key = err > 1.0
    share = float(w[key].sum() / w.sum()) if len(w) else 0.0
    return w, KeyframeStats(len(err), float(gain), round(mean, 4), int(key.sum()), round(share, 4))


def standstill_weights(speed: np.ndarray, waypoints: np.ndarray, rest_speed: float = 0.5,
                       go_m: float = 2.0) -> tuple[np.ndarray, BalanceStats]:
    """Per-sample weights [N] from speeds [N] and labels [N, T, 2] (see the module
    docstring). A class with no sample leaves the other's weights at 1 (nothing to
    balance against)."""
    speed, wp = np.asarray(speed, float), np.asarray(waypoints, float).reshape(len(speed), -1, 2)
    rest = speed < rest_speed
    go = rest & (wp[:, -1, 0] > go_m)
    n_rest, n_go = int(rest.sum()), int(go.sum())
    n_wait = n_rest - n_go
    w_go = w_wait = 1.0
    if n_go and n_wait:
        w_go, w_wait = n_rest / (2 * n_go), n_rest / (2 * n_wait)
    w = np.ones(len(speed))
    w[go] = w_go
    w[rest & ~go] = w_wait
    return w, BalanceStats(len(speed), n_rest, n_go, n_wait, round(w_go, 4), round(w_wait, 4))
