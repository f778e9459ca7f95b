"""The DAgger gate: when the expert takes the wheel from the learner, and for how long."""

import numpy as np
import pytest

from deepsight.sim.dagger import ExpertGate, GateConfig

GO = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]])  # the expert would pull away
HOLD = np.zeros((4, 2))  # the expert waits


def drive(gate: ExpertGate, steps: int, speed: float, plan: np.ndarray, events: dict, t0: float = 0.0) -> list[bool]:
    return [gate.expert_drives(t0 + 0.1 * i, speed, plan, events) for i in range(steps)]


def test_a_stall_where_the_expert_would_go_hands_over_for_takeover_s():
    gate = ExpertGate(GateConfig(stall_s=2.0, takeover_s=1.0))
    who = drive(gate, 40, 0.0, GO, {})
    # at rest 0.0 .. 1.9 s: the learner; 2.0 .. 2.9 s: the expert; then the learner stalls again
    assert who[:20] == [False] * 20 and who[20:30] == [True] * 10 and who[30:40] == [False] * 10
    assert gate.stats.takeovers == {"stall": 1} and gate.stats.expert_steps == 10 and gate.stats.learner_steps == 30


def test_waiting_where_the_expert_waits_too_is_no_stall():
    gate = ExpertGate(GateConfig(stall_s=1.0))
    assert not any(drive(gate, 50, 0.0, HOLD, {}))
    assert gate.stats.takeovers == {}


def test_a_new_infraction_triggers_once_and_old_ones_do_not():
    gate = ExpertGate(GateConfig(takeover_s=0.5))
    events = {"collisions_vehicle": [], "min_speed_infractions": ["slow"]}
    assert not any(drive(gate, 5, 8.0, GO, events))  # min speed is no trigger
    events["collisions_vehicle"].append("Agent collided")
    who = drive(gate, 10, 8.0, GO, events, t0=0.5)
    assert who == [True] * 5 + [False] * 5
    assert gate.stats.takeovers == {"collisions_vehicle": 1}


def test_disabled_gate_never_takes_over_and_bad_keys_are_named():
    gate = ExpertGate(GateConfig(enabled=False))
    assert not any(drive(gate, 40, 0.0, GO, {"collisions_layout": ["x"]}))
    with pytest.raises(ValueError, match="takover_s"):
        GateConfig.from_dict({"takover_s": 1.0})
    with pytest.raises(ValueError, match="vehicle_blocked"):
        GateConfig.from_dict({"infractions": ["vehicle_blocked"]})


def test_standing_after_a_collision_ends_the_roll_out():
    gate = ExpertGate(GateConfig(takeover_s=1.0, stuck_s=2.0))
    events = {"collisions_vehicle": []}
    drive(gate, 10, 0.0, HOLD, events)  # waiting without a collision is no reason to stop
    assert not gate.stuck
    events["collisions_vehicle"].append("Agent collided")
    drive(gate, 19, 0.0, HOLD, events, t0=1.0)
    assert not gate.stuck
    gate.expert_drives(3.0, 0.0, HOLD, events)
    assert gate.stuck and gate.stats.ended_stuck
