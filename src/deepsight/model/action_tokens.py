"""Waypoints <-> action tokens (Sec. 3.4 "Unified Training Strategy").

Two schemes (`ActionTokenConfig.scheme`):

- grid: the paper's K BEV grid cells, one token per waypoint. Cell (ix, iy) covers
  x in [x_min + ix*cell, x_min + (ix+1)*cell) (ego forward) and the same for y (ego right);
  token k = ix * ny + iy; decoding gives the cell centre, so the quantization error of an
  in-grid point is at most half a cell diagonal (cell * sqrt(2) / 2).
- pixel_offset: the released code's scheme, two tokens per waypoint: the x offset then the
  y offset from the ego, each rounded to `offset_resolution` metres, `offset_values` values
  per axis (511: -255 .. 255); error at most half a step per axis.

Targets outside the representable range are clipped to the nearest cell and counted.
`order=far_first` writes the waypoints last-first (the token span only: encode takes and
decode returns them in time order).

Decoding a generated span is strict: exactly the expected action tokens (x/y alternating
for pixel_offset), then the end token. Anything else (wrong count, a text or unknown
token, a missing end) is a counted failure (`DecodeResult.ok = False`, with the reason),
and the waypoints fall back to a constant-velocity rollout at the current speed, straight
ahead along the ego heading (`deepsight.conventions.constant_velocity`). The fallback
is a defined, safe-ish behaviour for closed loop, never a silent default: callers count
`ok` and report it.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from deepsight.conventions import constant_velocity
from deepsight.model.config import ActionTokenConfig


@dataclass
class EncodeResult:
    ids: list[int]  # vocabulary ids, tokens_per_trajectory of them
    clipped: int  # waypoints outside the representable range (clipped to it)


@dataclass
class DecodeResult:
    waypoints: np.ndarray  # [N, 2] metres, ego frame (x forward, y right)
    ok: bool  # False: malformed generation, waypoints are the fallback
    reason: str | None  # why it failed (None when ok)


class ActionTokenizer:
    """Maps waypoints to action-token ids and back.

    Action tokens occupy the contiguous vocabulary ids [first_id, first_id + size);
    `end_id` is the token that must close a trajectory span (None: not checked).
    `counts` accumulates encode clips and decode failures for logging.
    """

    def __init__(self, cfg: ActionTokenConfig, first_id: int = 0, end_id: int | None = None):
        self.cfg = cfg
        self.first_id = first_id
        self.end_id = end_id
        self.counts: Counter[str] = Counter()
        if cfg.scheme == "grid":
            self.nx = round((cfg.x_max - cfg.x_min) / cfg.cell)
            self.ny = round((cfg.y_max - cfg.y_min) / cfg.cell)
            self.size = self.nx * self.ny
            self.per_waypoint = 1
        else:
            self.half = cfg.offset_values // 2
            self.size = 2 * cfg.offset_values  # x tokens, then y tokens
            self.per_waypoint = 2

    # -- vocabulary -------------------------------------------------------------------
    @property
    def tokens_per_trajectory(self) -> int:
        return self.cfg.waypoints * self.per_waypoint

    def token_strings(self) -> list[str]:
        """The token texts, in id order, for the tokenizer to add."""
        if self.cfg.scheme == "grid":
            return [f"<|act_{k}|>" for k in range(self.size)]
        n = self.cfg.offset_values
        return [f"<|ax_{v - self.half}|>" for v in range(n)] + [f"<|ay_{v - self.half}|>" for v in range(n)]

    def allowed_ids(self, position: int) -> range:
        """The ids that may appear at `position` (0-based) of the action span."""
        if self.cfg.scheme == "grid":
            return range(self.first_id, self.first_id + self.size)
        n = self.cfg.offset_values
        start = self.first_id + (n if position % 2 else 0)
        return range(start, start + n)

    def is_action(self, token_id: int) -> bool:
        return self.first_id <= token_id < self.first_id + self.size

    def coordinates(self) -> np.ndarray:
        """Where each action token points, in id order: grid -> [K, 2] cell centres (x, y);
        pixel_offset -> [2n, 2] (axis 0 = x / 1 = y, offset in metres)."""
        if self.cfg.scheme == "grid":
            return self._points(range(self.first_id, self.first_id + self.size))
        n = self.cfg.offset_values
        offs = (np.arange(n) - self.half) * self.cfg.offset_resolution
        return np.concatenate([np.stack([np.zeros(n), offs], 1), np.stack([np.ones(n), offs], 1)])

    @property
    def max_error(self) -> float:
        """Largest quantization error of an in-range point: half a cell (step) diagonal."""
        step = self.cfg.cell if self.cfg.scheme == "grid" else self.cfg.offset_resolution
        return step * math.sqrt(2) / 2

    # -- encode / decode ----------------------------------------------------------------
    def encode(self, waypoints: np.ndarray) -> EncodeResult:
        """Waypoints [N, 2] (N = cfg.waypoints) -> token ids, clipping out-of-range points."""
        ids, clipped = self._quantize(waypoints)
        self.counts["encoded"] += 1
        self.counts["clipped_waypoints"] += clipped
        return EncodeResult(ids, clipped)

    def _quantize(self, waypoints: np.ndarray) -> tuple[list[int], int]:
        wp = np.asarray(waypoints, dtype=np.float64)
        if wp.shape != (self.cfg.waypoints, 2) or not np.isfinite(wp).all():
            raise ValueError(f"waypoints: expected finite [{self.cfg.waypoints}, 2], got "
                             f"{wp.shape} {wp.tolist()}")
        c = self.cfg
        if c.order == "far_first":
            wp = wp[::-1]
        if c.scheme == "grid":
            ix = np.floor((wp[:, 0] - c.x_min) / c.cell).astype(np.int64)
            iy = np.floor((wp[:, 1] - c.y_min) / c.cell).astype(np.int64)
            outside = (wp[:, 0] < c.x_min) | (wp[:, 0] > c.x_max) | (wp[:, 1] < c.y_min) | (wp[:, 1] > c.y_max)
            ix, iy = np.clip(ix, 0, self.nx - 1), np.clip(iy, 0, self.ny - 1)
            local = ix * self.ny + iy
        else:
            v = np.round(wp / c.offset_resolution).astype(np.int64)  # [N, 2]
            outside = (np.abs(v) > self.half).any(axis=1)
            v = np.clip(v, -self.half, self.half) + self.half
            local = np.stack([v[:, 0], v[:, 1] + c.offset_values], axis=1).reshape(-1)
        return [self.first_id + int(k) for k in local], int(outside.sum())

    def cell_centres(self, ids: Sequence[int]) -> np.ndarray:
        """A well-formed trajectory span -> its waypoints [N, 2] in time order (no
        validation: see `decode`)."""
        xy = self._points(ids)
        return xy[::-1].copy() if self.cfg.order == "far_first" else xy

    def _points(self, ids: Sequence[int]) -> np.ndarray:
        """Action ids -> the points they stand for [N, 2], in the ids' order."""
        local = np.asarray(ids, dtype=np.int64) - self.first_id
        c = self.cfg
        if c.scheme == "grid":
            ix, iy = local // self.ny, local % self.ny
            return np.stack([c.x_min + (ix + 0.5) * c.cell, c.y_min + (iy + 0.5) * c.cell], axis=1)
        return (local.reshape(-1, 2) - np.array([0, c.offset_values]) - self.half) * c.offset_resolution

    def decode(self, ids: Sequence[int], speed: float, vocab_size: int | None = None) -> DecodeResult:
        """A generated trajectory span (action tokens, then the end token if `end_id` is set)
        -> waypoints [N, 2]. Malformed spans fail with a reason and the constant-velocity
        fallback at `speed` m/s."""
        ids = [int(t) for t in ids]
        reason = self._malformed(ids, vocab_size)
        if reason is not None:
            return self.fail(speed, reason)
        self.counts["decoded"] += 1
        return DecodeResult(self.cell_centres(ids[: self.tokens_per_trajectory]).astype(np.float32), True, None)

    def refine(self, ids: Sequence[int], probs: Sequence[np.ndarray], radius: int) -> np.ndarray:
        """Sub-cell waypoints [N, 2] (time order) of a well-formed span: each token's point is
        the mean of the points within `radius` cells (grid: a (2r+1)^2 window; pixel_offset:
        +-r steps on its axis) around the chosen one, weighed by the model's probabilities
        there (`probs[i]`: [size], the softmax over the action block at span position i).
        Cell centres alone quantize a plan to `cell` metres: a 0.2 m lateral correction reads
        as 0. The window keeps the mean local, so a two-way choice (pass left or right, stop
        or go) is not averaged into a plan between the two. radius 0 = `cell_centres`."""
        if radius < 0:
            raise ValueError(f"radius={radius}: must be >= 0 (cells)")
        ids = [int(t) for t in ids[: self.tokens_per_trajectory]]
        if radius == 0:
            return self.cell_centres(ids)
        if len(probs) < len(ids) or any(np.shape(p) != (self.size,) for p in probs[: len(ids)]):
            raise ValueError(f"refine needs {len(ids)} probability vectors of size {self.size}")
        if getattr(self, "_xy", None) is None:  # built once: refine runs at every replan
            self._xy = self.coordinates()
        xy, c, pts = self._xy, self.cfg, []
        for i, t in enumerate(ids):
            k, p = t - self.first_id, np.asarray(probs[i], dtype=np.float64)
            if c.scheme == "grid":
                ix, iy = divmod(k, self.ny)
                gx = np.arange(max(ix - radius, 0), min(ix + radius, self.nx - 1) + 1)
                gy = np.arange(max(iy - radius, 0), min(iy + radius, self.ny - 1) + 1)
                win = (gx[:, None] * self.ny + gy[None, :]).ravel()
                w = p[win]
                pts.append((w[:, None] * xy[win]).sum(0) / w.sum() if w.sum() > 0 else xy[k])
            else:  # one axis per token: the offset in metres, on its own axis block
                n, lo = c.offset_values, (k // c.offset_values) * c.offset_values
                win = np.arange(max(k - radius, lo), min(k + radius, lo + n - 1) + 1)
                w = p[win]
                pts.append((w * xy[win, 1]).sum() / w.sum() if w.sum() > 0 else xy[k, 1])
        out = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
        return out[::-1].copy() if c.order == "far_first" else out

    def fail(self, speed: float, reason: str) -> DecodeResult:
        """A counted failure: the constant-velocity rollout at `speed`, straight ahead."""
        self.counts["decode_failed"] += 1
        fallback = constant_velocity(float(speed), self.cfg.waypoints, self.cfg.dt)
        return DecodeResult(fallback.astype(np.float32), False, reason)

    def _malformed(self, ids: list[int], vocab_size: int | None) -> str | None:
        n = self.tokens_per_trajectory
        for i, t in enumerate(ids):
            if t < 0 or (vocab_size is not None and t >= vocab_size):
                return f"unknown token id {t} at position {i}"
        body = ids[:n]
        for i, t in enumerate(body):
            if not self.is_action(t):
                return f"non-action token {t} at position {i}" if t != self.end_id else \
                    f"expected {n} action tokens, got {i}"
            if t not in self.allowed_ids(i):
                return f"{'y' if i % 2 else 'x'} offset expected at position {i}, got token {t}"
        if len(body) < n:
            return f"expected {n} action tokens, got {len(body)}"
        rest = ids[n:]
        if self.end_id is None:
            return f"expected {n} action tokens, got {len(ids)}" if rest else None
        if not rest:
            return "missing end token"
        if rest[0] != self.end_id:
            return (f"expected {n} action tokens, got more" if self.is_action(rest[0])
                    else f"expected end token after {n} action tokens, got {rest[0]}")
        if len(rest) > 1:
            return f"{len(rest) - 1} token(s) after the end token"
        return None

    def quantization_error(self, waypoints: np.ndarray) -> np.ndarray:
        """Per-waypoint distance [N] between waypoints and their decoded tokens."""
        ids, _ = self._quantize(waypoints)
        return np.linalg.norm(self.cell_centres(ids) - np.asarray(waypoints, dtype=np.float64), axis=1)
