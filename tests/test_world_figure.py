"""The paper's world-prediction figure from a trained run (deepsight.reports.world_figure)."""

from __future__ import annotations

import numpy as np
import pytest

from deepsight.reports.world_figure import _grid, main, pca_rgb, world_sample
from tests.test_drive import trained  # noqa: F401  (the tiny trained full run)


def test_pca_colours_and_the_patch_grid():
    rng = np.random.default_rng(0)
    rgb = pca_rgb(rng.normal(size=(50, 8)))
    assert rgb.shape == (50, 3) and rgb.min() >= 0.0 and rgb.max() <= 1.0
    assert _grid(16) == (0, 4) and _grid(17) == (1, 4)
    with pytest.raises(ValueError, match="no square patch grid"):
        _grid(7)


def test_the_figure_shows_targets_and_predictions_of_a_val_sample(trained, tmp_path):  # noqa: F811
    s = world_sample(trained, sample=0)
    assert s["target"].shape == s["pred"].shape and s["target"].ndim == 3  # [F, T, D]
    assert s["cosine"].shape == (s["target"].shape[0],) and np.all(np.abs(s["cosine"]) <= 1.0 + 1e-6)
    out = tmp_path / "world.png"
    assert main([str(trained), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main([str(trained), "--sample", "9999", "--out", str(out)]) == 2  # named, not a traceback
