"""The target-speed head (model.speed_head): its label, its loss, its prediction, and how
the agent drives by it (agent.speed)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from deepsight.drive.agent import retime
from deepsight.model.config import LossWeights
from deepsight.model.deepsight import plan_speed, two_hot
from deepsight.sim.controller import desired_speed
from tests.test_model_common import make_sample, tiny_model


def test_plan_speed_is_the_followers_desired_speed():
    rng = np.random.default_rng(0)
    plans = rng.uniform(-5, 20, (6, 4, 2)).astype(np.float32)
    got = plan_speed(torch.from_numpy(plans), 0.5).numpy()
    assert got == pytest.approx([desired_speed(p, 0.5) for p in plans], rel=1e-5)


@pytest.mark.parametrize("v", [0.0, 0.3, 3.0, 7.75, 24.0, 30.0])
def test_two_hot_keeps_the_speed_as_its_expectation(v):
    q = two_hot(torch.tensor([v]), 24)[0]
    assert q.sum() == pytest.approx(1.0)
    assert float(q @ torch.arange(25.0)) == pytest.approx(min(v, 24.0), abs=1e-5)
    assert int((q > 0).sum()) <= 2


def test_speed_head_adds_its_loss_and_predicts_an_expected_speed(tmp_path):
    torch.manual_seed(0)
    model = tiny_model(tmp_path, world="none", cot=True, speed_head=True, speed_max=12,
                       loss=LossWeights(speed=0.5))
    proc = model.make_processor()
    samples = [make_sample(i, model.cfg) for i in range(3)]
    b = proc(samples)
    out = model(b)
    assert set(out.losses) == {"traj", "cot", "speed"}
    assert out.speed_logits.shape == (3, 13)
    assert torch.allclose(out.loss, out.losses["traj"] + out.losses["cot"] + 0.5 * out.losses["speed"])
    # the head reads the prompt's last token: the same hidden state in the forward pass
    # (targets appended) and in predict (prompt only), so its speed is the forward's expectation
    model.eval()
    preds = model.predict(proc(samples, targets=False))
    with torch.no_grad():
        p = model(b).speed_logits.softmax(-1)
    expect = (p @ torch.arange(13.0)).tolist()
    assert [q.speed for q in preds] == pytest.approx(expect, abs=1e-4)
    # and it learns: a few steps on one batch move the expectation towards the labels
    label = plan_speed(b.waypoints, 0.5)
    model.train()
    opt = torch.optim.AdamW(model.speed_head.parameters(), lr=0.05)
    for _ in range(60):
        opt.zero_grad()
        o = model(b)
        o.losses["speed"].backward()
        opt.step()
    model.eval()
    after = torch.tensor([q.speed for q in model.predict(proc(samples, targets=False))])
    assert (after - label).abs().mean() < 0.5 * (torch.tensor(expect) - label).abs().mean()


def test_without_the_head_predictions_carry_no_speed(tmp_path):
    model = tiny_model(tmp_path, world="none", cot=False).eval()
    assert not hasattr(model, "speed_head")
    preds = model.predict(model.make_processor()([make_sample(0, model.cfg)], targets=False))
    assert preds[0].speed is None


def test_retime_drives_the_plans_path_at_the_given_speed():
    plan = np.array([[2.0, 0.0], [4.0, 0.0], [4.0, 2.0], [4.0, 4.0]])  # 4 m ahead, then 4 m right
    out = retime(plan, 6.0, 0.5)  # 3 m per step: 3, 6, 9, 12 m along the path
    assert out == pytest.approx(np.array([[3.0, 0.0], [4.0, 2.0], [4.0, 5.0], [4.0, 8.0]]))
    straight = retime(np.array([[1.0, 1.0], [2.0, 2.0], [2.5, 2.5], [2.5, 2.5]]), 6.0, 0.5)
    assert desired_speed(straight, 0.5) == pytest.approx(6.0)  # extrapolated past the plan's end
    assert retime(plan, 0.0, 0.5) == pytest.approx(np.zeros((4, 2)))  # the head brakes: the plan holds
    assert retime(np.zeros((4, 2)), 2.0, 0.5) == pytest.approx(np.array([[1.0, 0], [2, 0], [3, 0], [4, 0]]))
