"""The expert through the learned agent's interface (agent=expert_tokens)."""

from __future__ import annotations

import numpy as np
import pytest

from deepsight.drive.probe import TokenisedExpert
from deepsight.evaluate import drive
from deepsight.sim.agents import ExpertAgent
from deepsight.sim.routes import RouteSpec
from deepsight.sim.world import World

ROUTE = RouteSpec(7, "HardBreakRoute", 3, 0)


class Recording:
    """Wraps an agent and keeps every trajectory it hands the follower."""

    def __init__(self, agent):
        self.agent, self.name, self.sensors, self.handed = agent, agent.name, agent.sensors, []

    def reset(self, route, geometry):
        self.agent.reset(route, geometry)

    def act(self, obs):
        out = self.agent.act(obs)
        self.handed.append(np.asarray(out.waypoints, float).copy())
        return out


def test_every_step_unrounded_it_drives_as_the_expert():
    a, b = Recording(ExpertAgent()), Recording(TokenisedExpert(replan_hz=10.0, quantize=False))
    rec_a, steps_a, trace_a = drive(a, ROUTE, World(), max_steps=120)
    rec_b, steps_b, trace_b = drive(b, ROUTE, World(), max_steps=120)
    assert steps_a == steps_b == 120
    assert all(np.allclose(x, y) for x, y in zip(a.handed, b.handed, strict=True))
    assert [t["x"] for t in trace_a] == [t["x"] for t in trace_b]


def test_at_2hz_the_follower_gets_token_cells_held_between_replans():
    agent = TokenisedExpert(replan_hz=2.0)
    rec = Recording(agent)
    _, steps, _ = drive(rec, ROUTE, World(), max_steps=60)
    assert agent.replans == 12  # steps 0, 5, .., 55
    cell, tokens = agent.tokens.cfg.cell, agent.tokens
    for k in range(0, steps, 5):  # each replan hands the rounded plan itself: cell centres
        wp = rec.handed[k]
        ix = (wp[:, 0] - tokens.cfg.x_min) / cell - 0.5
        iy = (wp[:, 1] - tokens.cfg.y_min) / cell - 0.5
        assert np.allclose(ix, np.round(ix)) and np.allclose(iy, np.round(iy))
    report = agent.finish()
    assert report["replans"] == 12 and 0 < report["rounding_error_m"] <= cell * np.sqrt(2) / 2


def test_replan_rate_must_divide_the_world_rate():
    with pytest.raises(ValueError, match="replan_hz"):
        TokenisedExpert(replan_hz=3.0)
