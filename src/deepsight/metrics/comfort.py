"""Bench2Drive's Comfortness ("Driving Smoothness") from a route's `metric_info.json`.

Matches the reference script's behaviour, quirks included, so that published numbers
compare (see the module docstring of `deepsight.metrics.bench2drive`):

- the route is cut into 20-step chunks; a trailing chunk shorter than 20 is dropped; a
  route of 20 steps or fewer is scored as one chunk (1 or 0);
- longitudinal / lateral acceleration are the 2-D (x, y) acceleration projected on the
  2-D forward / right vectors, then Savitzky-Golay smoothed;
- "yaw rate" is the phase-unwrapped z angular velocity, smoothed; "yaw acceleration" is
  the same smoothed signal (the reference takes no derivative);
- jerk is the first derivative (delta 0.1 s) of the smoothed 2-D acceleration magnitude;
  longitudinal jerk is the first derivative of the smoothed longitudinal acceleration;
- every filter uses window min(7, chunk length) and order 2; bounds are strict.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.signal import savgol_filter

CHUNK = 20
WINDOW = 7
ORDER = 2
DT = 0.1  # the reference script assumes 0.1 s between logged steps

# (low, high) strict bounds; None means unbounded on that side.
BOUNDS = {
    "lon_acc": (-4.05, 2.40),
    "lat_acc": (-4.89, 4.89),
    "jerk": (-8.37, 8.37),
    "lon_jerk": (-4.13, 4.13),
    "yaw_acc": (-1.93, 1.93),
    "yaw_rate": (-0.95, 0.95),
}
FIELDS = ("acceleration", "angular_velocity", "forward_vector", "right_vector")
MIN_STEPS = ORDER + 1  # a Savitzky-Golay window must exceed the polynomial order


class MetricInfoError(ValueError):
    """A metric_info.json that cannot be read; the message names the file and step."""


@dataclass
class MetricInfo:
    """The per-step signals Comfortness needs, as [T, 3] arrays."""

    acceleration: np.ndarray
    angular_velocity: np.ndarray
    forward_vector: np.ndarray
    right_vector: np.ndarray

    def __len__(self) -> int:
        return len(self.acceleration)


def load_metric_info(path: Path) -> MetricInfo:
    """Read a Bench2Drive `metric_info.json` (a dict keyed by step, or a list of steps)."""
    try:
        raw = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise MetricInfoError(f"{path}: unreadable metric_info ({e})") from e
    if isinstance(raw, dict):
        keys = list(raw)
        if all(str(k).lstrip("-").isdigit() for k in keys):
            keys.sort(key=int)  # json keys are strings: order steps numerically
        steps = [(k, raw[k]) for k in keys]
    elif isinstance(raw, list):
        steps = list(enumerate(raw))
    else:
        raise MetricInfoError(f"{path}: expected a dict of steps or a list, got {type(raw).__name__}")
    cols: dict[str, list] = {f: [] for f in FIELDS}
    for key, step in steps:
        for f in FIELDS:
            v = step.get(f) if isinstance(step, dict) else None
            if not (isinstance(v, list | tuple) and len(v) >= 3):
                raise MetricInfoError(f"{path}: step {key}: field {f!r} missing or not a 3-vector")
            cols[f].append(v[:3])
    arrays = {f: np.asarray(v, dtype=float).reshape(-1, 3) for f, v in cols.items()}
    return MetricInfo(**arrays)


def _phase_unwrap(a: np.ndarray) -> np.ndarray:
    # Same as the reference: remove 2*pi jumps between successive samples.
    adj = np.zeros_like(a)
    adj[1:] = np.cumsum(np.round(np.diff(a) / (2 * np.pi)))
    return a - 2 * np.pi * adj


def _within(x: np.ndarray, bound: tuple[float, float]) -> bool:
    lo, hi = bound
    return bool(np.all((x > lo) & (x < hi)))


def chunk_signals(info: MetricInfo) -> dict[str, np.ndarray]:
    """The six comfort signals of one chunk (the whole of `info`)."""
    n = len(info)
    if n < MIN_STEPS:
        raise MetricInfoError(f"chunk of {n} steps is too short for a Savitzky-Golay filter")
    w = min(WINDOW, n)

    def smooth(x: np.ndarray, deriv: int = 0) -> np.ndarray:
        return savgol_filter(x, window_length=w, polyorder=ORDER, deriv=deriv, delta=DT)

    acc = info.acceleration[:, :2]
    lon = smooth(np.einsum("ij,ij->i", acc, info.forward_vector[:, :2]))
    lat = smooth(np.einsum("ij,ij->i", acc, info.right_vector[:, :2]))
    mag = smooth(np.hypot(acc[:, 0], acc[:, 1]))
    yaw = smooth(_phase_unwrap(info.angular_velocity[:, 2]))
    return {
        "lon_acc": lon,
        "lat_acc": lat,
        "jerk": smooth(mag, deriv=1),
        "lon_jerk": smooth(lon, deriv=1),
        "yaw_acc": yaw,  # the reference script's quirk: no derivative taken
        "yaw_rate": yaw,
    }


def chunk_is_comfortable(info: MetricInfo) -> bool:
    sig = chunk_signals(info)
    return all(_within(sig[k], BOUNDS[k]) for k in BOUNDS)


def _slice(info: MetricInfo, a: int, b: int) -> MetricInfo:
    return MetricInfo(*(getattr(info, f)[a:b] for f in FIELDS))


def route_comfort(info: MetricInfo) -> float:
    """Fraction of comfortable 20-step chunks of one route, in [0, 1].

    Raises MetricInfoError when the route has fewer than 3 logged steps.
    """
    n = len(info)
    if n <= CHUNK:
        return 1.0 if chunk_is_comfortable(info) else 0.0
    full = n // CHUNK  # the trailing partial chunk is dropped, as in the reference
    ok = [chunk_is_comfortable(_slice(info, i * CHUNK, (i + 1) * CHUNK)) for i in range(full)]
    return sum(ok) / len(ok)
