"""Bench2Drive scenario types on embedded roads, one small subclass each.

`SCENARIOS` maps the Bench2Drive type name (exactly as `deepsight.metrics.bench2drive
.ABILITIES` lists it) to its class; `get_scenario(name)` raises a clear error otherwise.
"""

from __future__ import annotations

from deepsight.sim.scenarios import emergency_brake, give_way, merging, overtaking, traffic_signs
from deepsight.sim.scenarios.base import Scenario, ScenarioError

SCENARIOS: dict[str, type[Scenario]] = {
    cls.name: cls
    for module in (merging, overtaking, emergency_brake, give_way, traffic_signs)
    for cls in vars(module).values()
    if isinstance(cls, type) and issubclass(cls, Scenario) and cls.name
}


def get_scenario(name: str) -> type[Scenario]:
    if name not in SCENARIOS:
        raise ScenarioError(f"unknown scenario type {name!r}; known: {', '.join(sorted(SCENARIOS))}")
    return SCENARIOS[name]


__all__ = ["SCENARIOS", "Scenario", "ScenarioError", "get_scenario"]
