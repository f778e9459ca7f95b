"""Hand-made Bench2Drive result records and metric_info.json bodies in the real format,
for the edge cases the published files do not have. Test fixtures only: no number made
here is ever reported as a result."""

from __future__ import annotations

import math
from typing import Any

from deepsight.metrics.bench2drive import INFRACTION_KEYS, penalty_factor


def speed_message(pct: float) -> str:
    return f"Average speed is {pct:.2f}% of the surrounding traffic's one"


def make_record(
    route_id: int,
    scenario: str,
    completion: float = 100.0,
    status: str | None = None,
    infractions: dict[str, list[str]] | None = None,
    speeds: list[float] = (),
    outside_percent: float = 0.0,
    junction_fraction: float | None = None,
) -> dict[str, Any]:
    """One route record in Bench2Drive's format, its scores derived by its definitions."""
    inf = {k: [] for k in INFRACTION_KEYS}
    for k, v in (infractions or {}).items():
        inf[k] = list(v)
    inf["min_speed_infractions"] = [speed_message(s) for s in speeds]
    pen = penalty_factor(inf, outside_percent)
    if status is None:
        penalised = any(v for k, v in inf.items() if k != "min_speed_infractions")
        status = ("Completed" if penalised else "Perfect") if completion >= 100 else "Failed - Agent got blocked"
    rec = {
        "route_id": f"RouteScenario_{route_id}_rep0",
        "scenario_name": f"{scenario}_1",
        "weather_id": "0",
        "save_name": f"RouteScenario_{route_id}_rep0_Embedded_{scenario}_1_0",
        "town_name": "Embedded",
        "status": status,
        "num_infractions": sum(len(v) for v in inf.values()),
        "infractions": inf,
        "scores": {"score_route": completion, "score_penalty": pen, "score_composed": completion * pen},
        "meta": {"route_length": 150.0, "duration_game": 30.0, "duration_system": 1.0},
    }
    if junction_fraction is not None:
        rec["meta"]["junction_fraction"] = junction_fraction
    return rec


def metric_info(steps: int, speed: float = 8.0, oscillation: float = 0.0, dt: float = 0.1) -> dict[str, dict]:
    """A metric_info.json body: constant speed along x, plus an optional sinusoidal
    lateral swerve of `oscillation` m/s^2 at 2 Hz (violent when large)."""
    out = {}
    for i in range(steps):
        t = i * dt
        lat = oscillation * math.sin(2 * math.pi * 2.0 * t)
        yaw_rate = 0.5 * oscillation * math.cos(2 * math.pi * 2.0 * t)
        out[str(i)] = {
            "acceleration": [0.0, lat, 0.0],
            "angular_velocity": [0.0, 0.0, yaw_rate],
            "forward_vector": [1.0, 0.0, 0.0],
            "right_vector": [0.0, 1.0, 0.0],
            "location": [speed * t, 0.0, 0.0],
            "rotation": [0.0, 0.0, 0.0],
        }
    return out
