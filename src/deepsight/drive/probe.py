"""The expert through the learned agent's interface (`agent=expert_tokens`): the ceiling
of what a perfect imitator of the expert's plans can score.

    python -m deepsight.evaluate agent=expert_tokens routes=dev10 [agent.replan_hz=2] \
        [agent.actions.cell=0.25] [agent.quantize=false]

The privileged expert plans every step (its state machine advances as when it drives
itself), but the follower only sees what `agent=deepsight` would hand it: the plan of
the last replan (`replan_hz`), held and re-sampled along time in between
(`deepsight.sim.agents.HeldPlan`), each waypoint rounded to its action token's cell
(`deepsight.model.action_tokens`, the training grid unless `actions` overrides it). A
model that reproduced every label exactly would drive like this; where this scores below
the expert itself, the interface (token resolution, replanning rate, follower) caps the
learner before any learning.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from deepsight.config import from_dict
from deepsight.model.action_tokens import ActionTokenizer
from deepsight.model.config import ActionTokenConfig
from deepsight.sim.agents import HeldPlan
from deepsight.sim.expert import Expert, ExpertConfig
from deepsight.sim.routes import RouteSpec
from deepsight.sim.state import MapGeometry, Observation, Trajectory


class TokenisedExpert:
    """See the module docstring. `expert`: ExpertConfig overrides."""

    name = "expert_tokens"

    def __init__(self, replan_hz: float = 2.0, hz: float = 10.0, quantize: bool = True,
                 actions: dict[str, Any] | None = None, expert: dict[str, Any] | None = None):
        if replan_hz <= 0 or abs(hz / replan_hz - round(hz / replan_hz)) > 1e-6:
            raise ValueError(f"agent.replan_hz={replan_hz} must divide the world's {hz} Hz")
        self.every, self.replan_hz, self.quantize = round(hz / replan_hz), replan_hz, quantize
        self.tokens = ActionTokenizer(from_dict(ActionTokenConfig, actions, "agent.actions"))
        self.expert = Expert(from_dict(ExpertConfig, expert, "expert config"))
        self.sensors: set[str] = set()
        self._reset_state()

    def _reset_state(self) -> None:
        self.held = HeldPlan(self.tokens.cfg.dt)
        self.step = 0
        self.replans = 0
        self.clipped = 0
        self.error_m: list[float] = []

    def reset(self, route: RouteSpec, geometry: MapGeometry) -> None:
        self.expert.reset(route, geometry)
        self._reset_state()

    def act(self, obs: Observation) -> Trajectory:
        plan = self.expert.plan(obs)
        if self.held.plan is None or self.step % self.every == 0:
            wp = np.asarray(plan.waypoints, float)
            if self.quantize:
                enc = self.tokens.encode(wp)
                self.clipped += enc.clipped
                q = self.tokens.decode(enc.ids, obs.ego.speed).waypoints
                self.error_m.append(float(np.linalg.norm(q - wp, axis=1).mean()))
                wp = q
            self.held.set(wp, obs)
            self.replans += 1
        self.step += 1
        return self.held.now(obs)

    @property
    def last_action(self) -> str:
        return self.expert.last_action

    def finish(self) -> dict[str, Any]:
        """Counters for agent.json: replans, clipped waypoints, mean rounding error."""
        return {"agent": self.name, "replan_hz": self.replan_hz, "replans": self.replans,
                "quantize": self.quantize, "clipped_waypoints": self.clipped,
                "rounding_error_m": float(np.mean(self.error_m)) if self.error_m else 0.0,
                "decode_failures": {}, "cot_fired": 0, "predictions": []}
