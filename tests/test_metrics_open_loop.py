"""Open-loop errors and the manoeuvre subsets the validation log reports."""

from __future__ import annotations

import numpy as np
import pytest

from deepsight.metrics.open_loop import l2_at, l2_errors, manoeuvre_masks


def test_l2_errors_and_the_two_conventions():
    gt = np.zeros((2, 4, 2))
    pred = gt.copy()
    pred[:, :, 0] = [1.0, 2.0, 3.0, 4.0]  # error grows 1 m per waypoint
    e = l2_errors(pred, gt)
    assert e.shape == (2, 4) and e[0].tolist() == [1.0, 2.0, 3.0, 4.0]
    assert l2_at(e, 2, "stp3") == pytest.approx(1.5) and l2_at(e, 2, "uniad") == pytest.approx(2.0)
    with pytest.raises(ValueError, match="shape"):
        l2_errors(pred[:, :3], gt)


def test_manoeuvre_masks_pick_turns_and_braking():
    speed = np.array([10.0, 10.0, 10.0, 1.0, 10.0])
    x = np.linspace(5, 20, 4)  # constant velocity at 10 m/s over 2 s
    gt = np.stack([np.stack([x, np.zeros(4)], 1),  # straight on
                   np.stack([x, np.linspace(0, 3, 4)], 1),  # a turn to the right
                   np.stack([x / 3, np.zeros(4)], 1),  # braking: 6.7 m of 20
                   np.stack([x / 10, np.zeros(4)], 1),  # slow already: not braking
                   np.stack([x, np.linspace(0, -1.5, 4)], 1)])  # a swerve to the left
    m = manoeuvre_masks(gt, speed)
    assert m["turn"].tolist() == [False, True, False, False, True]
    assert m["brake"].tolist() == [False, False, True, False, False]


def _box(x: float, y: float, length: float = 4.0, width: float = 2.0) -> np.ndarray:
    from deepsight.geometry import box_corners

    return box_corners(x, y, 0.0, length, width)


def test_collision_rates_in_both_conventions():
    """A lead car stopped 12 m ahead: driving on at 10 m/s hits it from 1 s, stopping
    short does not; a pedestrian on the plan counts for ST-P3 only; a step where the
    ground truth itself collides is left out of ST-P3."""
    from deepsight.metrics.open_loop import VEHICLE, WALKER, FutureBoxes, collision_rates

    lead = FutureBoxes(tuple(np.array([_box(12.0, 0.0)]) for _ in range(4)),
                       tuple(np.array([VEHICLE]) for _ in range(4)), (4.0, 2.0))
    walker = FutureBoxes(tuple(np.array([_box(5.0, 0.0, 0.6, 0.6)]) for _ in range(4)),
                         tuple(np.array([WALKER]) for _ in range(4)), (4.0, 2.0))
    on = np.stack([np.linspace(5, 20, 4), np.zeros(4)], 1)  # 5, 10, 15, 20 m
    stop = np.stack([np.array([3.0, 5.0, 6.0, 6.0]), np.zeros(4)], 1)
    r = collision_rates(np.stack([on, stop]), np.stack([stop, stop]), [lead, lead])
    # `on` at 10 m (its front at 12 m) touches the car's rear (10 m) at 1 s and 1.5 s; at
    # 2 s (20 m) the plan has passed through it: a step is a snapshot, not a swept volume
    assert [r[f"col_{t}"] for t in ("0.5s", "1s", "1.5s", "2s")] == [0.0, 0.5, 0.5, 0.0]
    assert r["col_stp3_2s"] == pytest.approx(2 / 8) and r["col_stp3_0.5s"] == 0.0
    assert r["col_gt_steps"] == 0.0
    # the walker at 5 m: UniAD counts vehicles only; the ground truth (`stop`, 3 to 6 m) hits
    # it on every step, so ST-P3 leaves every step out and has nothing to average
    r = collision_rates(np.stack([stop]), np.stack([stop]), [walker])
    assert r["col_2s"] == 0.0 and r["col_gt_steps"] == 4.0 and np.isnan(r["col_stp3_2s"])
    r = collision_rates(np.stack([stop]), np.stack([on + [0, 10]]), [walker])  # gt far to the side
    assert r["col_stp3_2s"] == 1.0 and r["col_2s"] == 0.0
