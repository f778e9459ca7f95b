"""The expert (trajectory, decisions) and the trajectory follower."""

from __future__ import annotations

import numpy as np
import pytest

from deepsight.evaluate import drive
from deepsight.geometry import plan_speed
from deepsight.metrics.bench2drive import is_success
from deepsight.sim.agents import ConstantSpeedAgent, ExpertAgent
from deepsight.sim.controller import FollowerConfig, TrajectoryFollower, aim_point
from deepsight.sim.routes import RouteSpec
from deepsight.sim.scenarios import SCENARIOS
from deepsight.sim.state import Trajectory
from deepsight.sim.world import World

EXPERT_ACTIONS = ("follow_lane", "accelerate", "decelerate", "stop", "overtake_left", "overtake_right",
                  "return_to_lane", "yield_emergency", "wait_gap", "turn_left", "turn_right",
                  "lane_change_left", "lane_change_right")


def test_plan_speed_and_aim_point() -> None:
    wps = np.array([[2.5, 0.0], [5.0, 0.0], [7.5, 0.0], [10.0, 0.0]])  # 5 m/s
    assert float(plan_speed(wps)) == pytest.approx(5.0)
    assert np.allclose(aim_point(wps, 4.0), [4.0, 0.0])
    assert np.allclose(aim_point(wps, 12.0), [12.0, 0.0])  # extrapolated past the end
    assert np.allclose(aim_point(np.zeros((4, 2)), 4.0), [4.0, 0.0])  # standing: straight ahead


def test_follower_throttle_brake_and_steer() -> None:
    f = TrajectoryFollower()
    fast = Trajectory(np.array([[5.0, 0.0], [10.0, 0.0], [15.0, 0.0], [20.0, 0.0]]))
    c = f.control(fast, speed=2.0)
    assert c.brake == 0.0 and 0.0 < c.throttle <= 0.75  # throttle cap
    for _ in range(30):
        c = f.control(fast, speed=2.0)
    assert c.throttle == pytest.approx(0.75)
    stop = Trajectory(np.zeros((4, 2)))
    c = f.control(stop, speed=5.0)
    assert c.throttle == 0.0 and c.brake > 0.5  # desired < 0.4 m/s: brake
    slower = Trajectory(fast.waypoints * 0.5)  # desired 5 m/s at 8 m/s: ratio > 1.1
    c = f.control(slower, speed=8.0)
    assert c.throttle == 0.0 and 0.0 < c.brake < 1.0
    f.reset()
    right = Trajectory(np.array([[3.0, 0.5], [6.0, 1.5], [9.0, 3.0], [12.0, 5.0]]))
    steers = [f.control(right, speed=6.0).steer for _ in range(6)]
    assert all(s > 0 for s in steers)  # waypoints to the right (+y): steer right
    step = FollowerConfig().max_steer_rate / FollowerConfig().hz
    assert all(abs(b - a) <= step + 1e-9 for a, b in zip([0.0] + steers, steers, strict=False))  # rate limited


def test_expert_trajectory_and_actions() -> None:
    w, agent = World(), ExpertAgent()
    route = RouteSpec(1, "ParkedObstacle", 2, 0)
    obs = w.reset(route)
    agent.reset(route, w.geometry)
    actions = set()
    while not w.done:
        traj = agent.act(obs)
        assert isinstance(traj, Trajectory) and traj.waypoints.shape == (4, 2) and traj.dt == 0.5
        assert np.all(np.diff(traj.waypoints[:, 0]) >= -1e-6)  # ego frame: ahead of the car
        assert agent.last_action in EXPERT_ACTIONS
        actions.add(agent.last_action)
        obs = w.step(traj)
    assert {"overtake_left", "return_to_lane", "accelerate"} <= actions
    assert is_success(w.record())


@pytest.mark.parametrize("scenario", ["HighwayCutIn", "InvadingTurn", "EnterActorFlow"])
def test_expert_solves_what_constant_speed_fails(scenario: str) -> None:
    route = RouteSpec(2, scenario, 2, 2)
    expert, _, _ = drive(ExpertAgent(), route, World())
    assert is_success(expert), expert["infractions"]
    const, _, _ = drive(ConstantSpeedAgent(), route, World())
    assert not is_success(const)


@pytest.mark.slow
def test_expert_every_scenario_type() -> None:
    failed = []
    for name in sorted(SCENARIOS):
        for seed in (11, 12):
            rec, _, _ = drive(ExpertAgent(), RouteSpec(seed, name, seed, seed % 5), World())
            if not is_success(rec):
                failed.append((name, seed, {k: v for k, v in rec["infractions"].items() if v}))
    assert not failed, failed
