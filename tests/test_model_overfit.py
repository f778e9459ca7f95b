"""A tiny model learns: it overfits a handful of samples in seconds, through the same
forward, loss and greedy decoding that training and evaluation use."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.conftest import one_thread
from tests.test_model_common import make_sample, tiny_model


@pytest.mark.parametrize("world,order", [("features", "near_first"), ("codes", "near_first"),
                                         ("features", "far_first")])
def test_tiny_model_overfits_a_handful_of_samples(tmp_path, world, order):
    model = tiny_model(tmp_path, world=world, order=order)
    samples = [make_sample(i, model.cfg) for i in range(4)]  # two with a CoT text, two simple
    b = model.make_processor()(samples)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=3e-3)
    model.train()
    with torch.no_grad():
        first = {k: float(v) for k, v in model(b).losses.items()}
    with one_thread():
        for _ in range(150):
            out = model(b)
            opt.zero_grad()
            out.loss.backward()
            opt.step()
    with torch.no_grad():
        last = {k: float(v) for k, v in model(b).losses.items()}
    assert last["traj"] < 0.05 * first["traj"] and last["cot"] < 0.05 * first["cot"]
    assert last["world"] < 0.2 * first["world"]

    model.eval()
    preds = model.predict(b)
    for s, p in zip(samples, preds, strict=True):
        assert p.ok, p.reason
        gt = s["waypoints"]
        assert np.allclose(p.waypoints, model.actions.cell_centres(model.actions.encode(gt).ids))  # its cell
        assert np.linalg.norm(p.waypoints - gt, axis=1).max() <= model.actions.max_error + 1e-6
        assert p.cot == s["cot"]  # the hard text, or None for the placeholder
        if world == "codes":
            assert p.codes.tolist() == s["world_target"].tolist()
