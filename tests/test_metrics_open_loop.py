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
