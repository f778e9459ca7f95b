"""Standstill balancing: pulling away and waiting weigh the same at rest."""

import numpy as np
import pytest

from deepsight.data.balance import standstill_weights
from deepsight.data.samples import SampleKey


class Motions:
    """A builder stand-in: (speed, label) per key frame."""

    def __init__(self, rows):
        self.rows = rows

    def motion(self, key):
        v, x = self.rows[key.frame]
        return v, np.array([[x / 4 * k, 0.0] for k in range(1, 5)])


def test_go_and_wait_at_rest_get_equal_total_weight():
    rows = [(0.0, 4.0)] + [(0.0, 0.5)] * 5 + [(8.0, 16.0)] * 4  # 1 pulls away, 5 wait, 4 moving
    keys = [SampleKey(0, i) for i in range(len(rows))]
    w, stats = standstill_weights(Motions(rows), keys, progress=False)
    assert (stats.standstill, stats.go, stats.wait) == (6, 1, 5)
    assert w[0] == pytest.approx(3.0) and w[1:6] == pytest.approx([0.6] * 5)  # 3.0 total each
    assert w[6:] == pytest.approx([1.0] * 4)
    assert w.sum() == pytest.approx(len(rows))  # the total weight is unchanged


def test_nothing_to_balance_leaves_weights_at_one():
    rows = [(0.0, 0.5)] * 3 + [(5.0, 10.0)]
    w, stats = standstill_weights(Motions(rows), [SampleKey(0, i) for i in range(4)], progress=False)
    assert stats.go == 0 and w == pytest.approx([1.0] * 4)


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
