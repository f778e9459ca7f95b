"""Action tokens: exact round trip, quantization error, clipping, strict decoding."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deepsight.conventions import constant_velocity
from deepsight.model.action_tokens import ActionTokenizer
from deepsight.model.config import ActionTokenConfig

FIRST, END, VOCAB = 100, 7, 20000


def grid(**kw) -> ActionTokenizer:
    return ActionTokenizer(ActionTokenConfig(**kw), first_id=FIRST, end_id=END)


def offsets(**kw) -> ActionTokenizer:
    return ActionTokenizer(ActionTokenConfig(scheme="pixel_offset", **kw), first_id=FIRST, end_id=END)


def test_grid_size_and_every_cell_round_trips():
    at = grid()  # defaults: x [-4, 60], y [-20.25, 20.25], 0.5 m
    assert (at.nx, at.ny, at.size, at.tokens_per_trajectory) == (128, 81, 10368, 4)
    ids = np.arange(FIRST, FIRST + at.size)
    centres = at.cell_centres(ids)  # every cell centre encodes back to its own token
    back = [at.encode(centres[i: i + 4]).ids for i in range(0, at.size, 4)]
    assert np.array_equal(np.concatenate(back), ids)
    assert centres.min(0).tolist() == [-3.75, -20.0] and centres.max(0).tolist() == [59.75, 20.0]
    assert 0.0 in centres[:, 1]  # straight ahead is a cell centre, not a boundary


@pytest.mark.parametrize("make", [grid, offsets])
def test_quantization_error_within_half_cell_diagonal(make):
    at = make()
    rng = np.random.default_rng(0)
    pts = np.stack([rng.uniform(-3.9, 59.9, 4000), rng.uniform(-19.9, 19.9, 4000)], 1)
    err = np.concatenate([at.quantization_error(pts[i: i + 4]) for i in range(0, len(pts), 4)])
    step = 0.5 if at.cfg.scheme == "grid" else 0.25
    assert at.max_error == pytest.approx(step * math.sqrt(2) / 2)
    print(f"\n{at.cfg.scheme}: quantization error mean {err.mean():.4f} m, max {err.max():.4f} m "
          f"(bound {at.max_error:.4f} m)")
    assert err.max() <= at.max_error + 1e-9
    assert err.max() > 0.9 * at.max_error  # the bound is tight: the cells are really that size
    assert err.mean() == pytest.approx(0.3826 * step, rel=0.05)  # mean distance to a square's centre


def test_grid_decode_gives_cell_centres():
    at = grid()
    wp = np.array([[0.1, 0.1], [5.26, -1.4], [10.0, 0.0], [59.99, -19.99]])
    enc = at.encode(wp)
    assert enc.clipped == 0 and len(enc.ids) == 4
    dec = at.decode(enc.ids + [END], speed=3.0)
    assert dec.ok and dec.reason is None
    assert dec.waypoints.tolist() == [[0.25, 0.0], [5.25, -1.5], [10.25, 0.0], [59.75, -20.0]]


def test_pixel_offset_two_tokens_per_waypoint():
    at = offsets()  # 511 values per axis at 0.25 m: -63.75 .. 63.75 m
    assert at.size == 1022 and at.tokens_per_trajectory == 8
    wp = np.array([[1.0, -0.5], [2.1, 0.0], [3.3, 0.6], [4.0, 1.24]])
    enc = at.encode(wp)
    xs, ys = enc.ids[0::2], enc.ids[1::2]
    assert all(FIRST <= t < FIRST + 511 for t in xs) and all(FIRST + 511 <= t < FIRST + 1022 for t in ys)
    assert enc.ids[0] == FIRST + 255 + 4 and enc.ids[1] == FIRST + 511 + 255 - 2  # +4 and -2 steps
    dec = at.decode(enc.ids + [END], speed=0.0)
    assert dec.ok and np.allclose(dec.waypoints, [[1.0, -0.5], [2.0, 0.0], [3.25, 0.5], [4.0, 1.25]])
    assert at.token_strings()[0] == "<|ax_-255|>" and at.token_strings()[-1] == "<|ay_255|>"


@pytest.mark.parametrize("make", [grid, offsets])
def test_far_first_writes_the_span_last_waypoint_first_and_decodes_in_time_order(make):
    wp = np.array([[1.0, -0.5], [2.1, 0.0], [3.3, 0.6], [4.0, 1.25]])
    near, far = make(), make(order="far_first")
    ids, rev = near.encode(wp).ids, far.encode(wp).ids
    k = near.per_waypoint
    spans = [ids[i: i + k] for i in range(0, len(ids), k)]
    assert rev == [t for span in spans[::-1] for t in span]  # the same tokens, waypoints reversed
    assert np.array_equal(far.decode(rev + [END], speed=0.0).waypoints, near.decode(ids + [END], speed=0.0).waypoints)
    assert np.array_equal(far.quantization_error(wp), near.quantization_error(wp))
    assert np.array_equal(far.coordinates(), near.coordinates())  # per token: the soft targets do not move
    with pytest.raises(Exception, match="actions.order"):
        make(order="backwards")


@pytest.mark.parametrize("make,far", [(grid, [[70.0, 0.0], [10.0, -25.0]]), (offsets, [[70.0, 0.0], [10.0, -64.0]])])
def test_out_of_range_targets_are_clipped_and_counted(make, far):
    at = make()
    wp = np.array([[1.0, 0.0], [2.0, 0.0], *far])
    enc = at.encode(wp)
    assert enc.clipped == 2 and at.counts["clipped_waypoints"] == 2
    dec = at.decode(enc.ids + [END], speed=1.0)
    assert dec.ok
    edge = 59.75 if at.cfg.scheme == "grid" else 63.75
    assert dec.waypoints[2, 0] == pytest.approx(edge)
    assert dec.waypoints[3, 1] == pytest.approx(-20.0 if at.cfg.scheme == "grid" else -63.75)


@pytest.mark.parametrize("tokens,reason", [
    ([FIRST, FIRST + 1, FIRST + 2, END], "expected 4 action tokens, got 3"),
    ([FIRST, FIRST + 1, 42, FIRST + 3, END], "non-action token 42 at position 2"),
    ([FIRST, FIRST + 1, FIRST + 2, FIRST + 3, FIRST + 4, END], "expected 4 action tokens, got more"),
    ([FIRST, FIRST + 1, FIRST + 2, FIRST + 3], "missing end token"),
    ([FIRST, FIRST + 1, FIRST + 2, FIRST + 3, 42], "expected end token after 4 action tokens, got 42"),
    ([FIRST, FIRST + 1, FIRST + 2, FIRST + 3, END, END], "1 token(s) after the end token"),
    ([FIRST, VOCAB + 5, FIRST + 2, FIRST + 3, END], f"unknown token id {VOCAB + 5} at position 1"),
    ([], "expected 4 action tokens, got 0"),
])
def test_malformed_generation_is_a_counted_failure_with_fallback(tokens, reason):
    at = grid()
    dec = at.decode(tokens, speed=6.0, vocab_size=VOCAB)
    assert not dec.ok and dec.reason == reason
    assert np.allclose(dec.waypoints, constant_velocity(6.0))  # [[3, 0], [6, 0], [9, 0], [12, 0]]
    assert dec.waypoints[3].tolist() == [12.0, 0.0]
    assert at.counts["decode_failed"] == 1 and at.counts["decoded"] == 0


def test_pixel_offset_axis_order_is_checked():
    at = offsets()
    good = at.encode(np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]])).ids
    swapped = [good[1], good[0]] + good[2:]
    dec = at.decode(swapped + [END], speed=2.0)
    assert not dec.ok and dec.reason.startswith("x offset expected at position 0")


def test_encode_rejects_bad_waypoints():
    with pytest.raises(ValueError, match=r"expected finite \[4, 2\]"):
        grid().encode(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="finite"):
        grid().encode(np.array([[np.nan, 0.0]] * 4))


def _probs(at: ActionTokenizer, mass: dict[int, float]) -> np.ndarray:
    p = np.full(at.size, 1e-12)
    for k, v in mass.items():
        p[k] = v
    return p / p.sum()


def test_refine_grid_is_the_local_probability_weighted_mean():
    at = grid()
    centre = at.encode(np.array([[10.0, 0.0]] * 4)).ids  # the cell of (10.25, 0) four times
    k = centre[0] - FIRST
    right, far_left = k + 1, k - 10  # 0.5 m to the right; 5 m to the left (outside a radius-2 window)
    probs = [_probs(at, {k: 0.6, right: 0.4})] * 2 + [_probs(at, {k: 0.5, far_left: 0.5})] * 2
    assert np.array_equal(at.refine(centre, probs, 0), at.cell_centres(centre))
    out = at.refine(centre, probs, 2)
    assert np.allclose(out[:2], [[10.25, 0.2]] * 2, atol=1e-6)  # 0.6 * 0 + 0.4 * 0.5
    assert np.allclose(out[2:], [[10.25, 0.0]] * 2, atol=1e-6)  # the far mode is not averaged in
    at_edge = at.encode(np.array([[-3.9, -20.2]] * 4)).ids  # a corner cell: the window is clipped
    assert np.allclose(at.refine(at_edge, [_probs(at, {at_edge[0] - FIRST: 1.0})] * 4, 2), [[-3.75, -20.0]] * 4)
    with pytest.raises(ValueError, match="radius"):
        at.refine(centre, probs, -1)
    with pytest.raises(ValueError, match="probability vectors"):
        at.refine(centre, probs[:2], 1)


def test_refine_pixel_offset_stays_on_each_tokens_axis():
    at = offsets()
    ids = at.encode(np.array([[2.0, 0.0]] * 4)).ids  # x: +8 steps, y: 0
    kx, ky = ids[0] - FIRST, ids[1] - FIRST
    px = _probs(at, {kx: 0.5, kx + 1: 0.5})  # halfway to x = 2.25
    py = _probs(at, {ky: 0.75, ky - 1: 0.25, kx + 2: 0.9})  # an x token's mass never moves a y offset
    out = at.refine(ids, [px, py] * 4, 1)
    assert np.allclose(out, [[2.125, -0.0625]] * 4, atol=1e-6)


def test_refine_far_first_returns_time_order():
    at = grid(order="far_first")
    wp = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]])
    ids = at.encode(wp).ids
    probs = [_probs(at, {t - FIRST: 1.0}) for t in ids]
    assert np.allclose(at.refine(ids, probs, 1), at.cell_centres(ids))
    assert at.refine(ids, probs, 1)[0, 0] < at.refine(ids, probs, 1)[-1, 0]
