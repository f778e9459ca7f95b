"""Trajectory -> control, in the Bench2DriveZoo manner.

The waypoints are ego positions at 0.5 s steps in the ego frame (x forward, y right).

- desired speed = 2 x the mean spacing of [ego, wp1, ..., wpN] (metres per 0.5 s -> m/s);
- lateral: a PID on the steering that points the car at the aim point about
  `lookahead_m` ahead along the waypoints (further at speed: `lookahead_s` x v); the
  proportional term is the pure-pursuit wheel angle for the world's bicycle model;
- longitudinal: a speed PID gives throttle (capped at `max_throttle` = 0.75); it brakes
  when desired < `brake_speed` (0.4 m/s) or speed / desired > `brake_ratio` (1.1), with a
  brake proportional to the excess speed (Bench2DriveZoo brakes fully; highway-env has no
  brake dynamics, so a graded brake keeps the deceleration realistic);
- the steering command is rate-limited (`max_steer_rate` per second) because highway-env
  applies steering instantly.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from deepsight.geometry import plan_speed
from deepsight.sim.state import Control, Trajectory


class PID:
    """Bench2DriveZoo's PID: P on the error, I on the mean of a window, D on the last change."""

    def __init__(self, kp: float, ki: float, kd: float, window: int = 20):
        self.kp, self.ki, self.kd = kp, ki, kd
        self.window: deque[float] = deque([0.0] * window, maxlen=window)

    def step(self, error: float) -> float:
        self.window.append(error)
        integral = float(np.mean(self.window))
        derivative = self.window[-1] - self.window[-2]
        return self.kp * error + self.ki * integral + self.kd * derivative

    def reset(self) -> None:
        for i in range(len(self.window)):
            self.window[i] = 0.0


@dataclass
class FollowerConfig:
    lookahead_m: float = 4.0
    lookahead_s: float = 0.45
    steer_kp: float = 0.7  # 1.0 is exact pure pursuit; 0.7 damps the response to abrupt paths
    steer_ki: float = 0.1
    steer_kd: float = 0.1
    speed_kp: float = 0.3
    speed_ki: float = 0.3
    speed_kd: float = 0.0
    window: int = 20
    brake_speed: float = 0.4
    brake_ratio: float = 1.1
    max_throttle: float = 0.75
    brake_gain: float = 0.25  # brake per m/s above the desired speed
    hold_brake: float = 0.6  # brake while the desired speed is (about) zero
    max_steer_rate: float = 1.2  # steer units per second (full lock from centre in 0.8 s)
    max_steer_deg: float = 40.0  # must match the world's
    half_length: float = 2.45  # the ego's L/2 in the bicycle model
    hz: float = 10.0


def aim_point(waypoints: np.ndarray, distance: float) -> np.ndarray:
    """The point `distance` metres along [origin, waypoints...] (extrapolated past the end)."""
    pts = np.vstack([np.zeros((1, 2)), np.asarray(waypoints, float).reshape(-1, 2)])
    seg = np.diff(pts, axis=0)
    ln = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(ln)])
    if cum[-1] < 1e-3:
        return np.array([distance, 0.0])
    if distance >= cum[-1]:
        k = int(np.nonzero(ln > 1e-6)[0][-1])
        return pts[k + 1] + seg[k] / ln[k] * (distance - cum[-1])
    k = int(np.searchsorted(cum, distance, side="right") - 1)
    return pts[k] + seg[k] / max(ln[k], 1e-9) * (distance - cum[k])


class TrajectoryFollower:
    """Turns a Trajectory into throttle / steer / brake (stateful: call `reset` per route)."""

    def __init__(self, cfg: FollowerConfig | None = None):
        self.cfg = cfg or FollowerConfig()
        c = self.cfg
        self.turn = PID(c.steer_kp, c.steer_ki, c.steer_kd, c.window)
        self.speed_pid = PID(c.speed_kp, c.speed_ki, c.speed_kd, c.window)
        self.steer = 0.0
        self.last: dict[str, float] = {}

    def reset(self) -> None:
        self.turn.reset()
        self.speed_pid.reset()
        self.steer = 0.0

    def control(self, traj: Trajectory, speed: float) -> Control:
        c = self.cfg
        wps = np.asarray(traj.waypoints, float).reshape(-1, 2)
        if len(wps) == 0:
            raise ValueError("a Trajectory needs at least one waypoint")
        desired = float(plan_speed(wps, traj.dt))
        # lateral: pure-pursuit wheel angle toward the aim point, through the PID
        ld = max(c.lookahead_m, c.lookahead_s * speed)
        aim = aim_point(wps, ld)
        alpha = math.atan2(aim[1], aim[0])
        dist = max(float(np.hypot(*aim)), 1e-3)
        sin_beta = np.clip(2 * math.sin(alpha) / dist * c.half_length, -1.0, 1.0)
        wheel = math.atan(2 * math.tan(math.asin(sin_beta)))
        target = self.turn.step(wheel / math.radians(c.max_steer_deg))
        step = c.max_steer_rate / c.hz
        self.steer = float(np.clip(np.clip(target, self.steer - step, self.steer + step), -1.0, 1.0))
        # longitudinal
        brake = desired < c.brake_speed or speed / max(desired, 1e-6) > c.brake_ratio
        if brake:
            self.speed_pid.step(0.0)  # no wind-up while braking
            b = c.brake_gain * max(speed - desired, 0.0)
            if desired < c.brake_speed:
                b = max(b, c.hold_brake if speed < 1.0 else b + 0.2)
            out = Control(throttle=0.0, steer=self.steer, brake=float(np.clip(b, 0.0, 1.0)))
        else:
            u = self.speed_pid.step(desired - speed)
            out = Control(throttle=float(np.clip(u, 0.0, c.max_throttle)), steer=self.steer, brake=0.0)
        self.last = {"desired_speed": desired, "aim_x": float(aim[0]), "aim_y": float(aim[1])}
        return out
