"""Standstill balancing: pulling away and waiting weigh the same at rest."""

import numpy as np
import pytest

from deepsight.data.balance import keyframe_weights, motions, standstill_weights
from deepsight.data.samples import SampleKey


def arrays(rows):
    """(speed, label) rows -> speeds [N] and straight-ahead labels [N, 4, 2] ending at x."""
    speed = np.array([v for v, _ in rows], float)
    wp = np.array([[[x / 4 * k, 0.0] for k in range(1, 5)] for _, x in rows], float)
    return speed, wp


def test_go_and_wait_at_rest_get_equal_total_weight():
    rows = [(0.0, 4.0)] + [(0.0, 0.5)] * 5 + [(8.0, 16.0)] * 4  # 1 pulls away, 5 wait, 4 moving
    w, stats = standstill_weights(*arrays(rows))
    assert (stats.standstill, stats.go, stats.wait) == (6, 1, 5)
    assert w[0] == pytest.approx(3.0) and w[1:6] == pytest.approx([0.6] * 5)  # 3.0 total each
    assert w[6:] == pytest.approx([1.0] * 4)
    assert w.sum() == pytest.approx(len(rows))  # the total weight is unchanged


def test_nothing_to_balance_leaves_weights_at_one():
    rows = [(0.0, 0.5)] * 3 + [(5.0, 10.0)]
    w, stats = standstill_weights(*arrays(rows))
    assert stats.go == 0 and w == pytest.approx([1.0] * 4)


def test_keyframes_weigh_by_what_constant_velocity_misses():
    # at 8 m/s constant velocity ends at 16 m: going on costs it 0, braking to 6 m costs 10
    # (capped at 5), pulling away from rest to 4 m costs 4
    rows = [(8.0, 16.0)] * 6 + [(8.0, 6.0), (0.0, 4.0)]
    speed, wp = arrays(rows)
    wp[5, :, 1] = [0.0, 0.5, 1.0, 2.0]  # a turn: 2 m to the side
    w, stats = keyframe_weights(speed, wp, gain=1.0)
    err = np.array([0, 0, 0, 0, 0, 2.0, 5.0, 4.0])
    assert w == pytest.approx(1.0 + err / err.mean())
    assert (stats.keyframes, stats.samples) == (3, 8) and stats.mean_error_m == pytest.approx(err.mean())
    assert stats.keyframe_weight_share == pytest.approx(w[5:].sum() / w.sum(), abs=1e-4)
    flat, _ = keyframe_weights(speed[:5], wp[:5], gain=1.0)  # nothing to weigh: all 1
    assert flat == pytest.approx([1.0] * 5)
    with pytest.raises(ValueError, match="data.keyframe_gain"):  # negative weights would be drawn
        keyframe_weights(speed, wp, gain=-1.0)


def test_motions_reads_every_key(tmp_path):
    class Builder:
        def motion(self, key):
            return float(key.frame), np.full((4, 2), key.frame, float)

    speed, wp = motions(Builder(), [SampleKey(0, i) for i in (3, 5)], progress=False)
    assert speed.tolist() == [3.0, 5.0] and wp.shape == (2, 4, 2) and wp[1, 0, 0] == 5.0


def test_the_training_loader_draws_with_the_weights(tmp_path):
    from deepsight.data.datamodule import DeepSightDataModule

    class Clip:
        def __init__(self, name):
            self.name, self.path, self.frames, self.meta = name, tmp_path / name, 60, {"scenario": "S"}

    clips = [Clip(f"Scenario{i}_Embedded_Route{i}_Weather0") for i in range(4)]
    keys = [SampleKey(c, t) for c in range(4) for t in range(0, 20, 5)]

    class Builder:
        def __call__(self, key):
            return key

    only_frame_0 = lambda ks: [1.0 if k.frame == 0 else 0.0 for k in ks]  # noqa: E731
    dm = DeepSightDataModule(clips, keys, Builder(), collate=list, batch_size=4, val_fraction=0.25,
                             train_weights=only_frame_0)
    drawn = [k for batch in dm.train_dataloader() for k in batch]
    assert len(drawn) == len(dm.train_keys) and {k.frame for k in drawn} == {0}
