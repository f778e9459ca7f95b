"""Planar geometry shared by every layer: ego-frame transforms, angle wrapping, box corners.

Conventions: world x, y in metres, yaw in radians; the ego frame has x forward and y to
the right of the heading in the world's handedness (positive y is the rotation of x by
+90 degrees), as Bench2Drive's ego-frame waypoints.
"""

from __future__ import annotations

import math

import numpy as np


def to_ego(points: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    """World points [..., 2] into the ego frame at (x, y, yaw)."""
    c, s = np.cos(yaw), np.sin(yaw)
    d = np.asarray(points, dtype=np.float64) - np.array([x, y])
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def to_world(points: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    """Ego-frame points [..., 2] at (x, y, yaw) into the world."""
    c, s = np.cos(yaw), np.sin(yaw)
    p = np.asarray(points, dtype=np.float64)
    return np.stack([x + p[..., 0] * c - p[..., 1] * s, y + p[..., 0] * s + p[..., 1] * c], axis=-1)


def plan_speed(waypoints, dt: float = 0.5):
    """Mean speed (m/s) of plans [..., A, 2] that start at the ego (the origin): the path
    length of [origin, waypoints...] over A steps of dt. What the trajectory follower drives
    at and what the target-speed head learns; numpy arrays and torch tensors alike."""
    steps = waypoints[..., 1:, :] - waypoints[..., :-1, :]
    legs = (steps**2).sum(-1) ** 0.5  # [..., A-1]
    length = (waypoints[..., 0, :] ** 2).sum(-1) ** 0.5
    for k in range(legs.shape[-1]):  # leg by leg from the ego: the follower's order, so its drives keep their bits
        length = length + legs[..., k]
    return length / waypoints.shape[-2] / dt


def wrap_angle(a: float) -> float:
    """An angle in [-pi, pi) (highway-env lets headings run on past a full turn)."""
    return float((a + math.pi) % (2 * math.pi) - math.pi)


# CARLA's compass (IMU sensor, and Bench2Drive's annotation `theta`): 0 = north = CARLA -y,
# clockwise, so east (+x) is pi/2. The one place that convention is turned into yaw (+x = 0,
# toward +y positive): the leaderboard agent and the Bench2Drive clip reader
# (deepsight.data.bench2drive, which derives it) call this.
COMPASS_TO_YAW = -math.pi / 2


def compass_to_yaw(compass: float) -> float:
    """CARLA yaw (radians, wrapped to [-pi, pi)) of a compass heading."""
    return wrap_angle(compass + COMPASS_TO_YAW)


def box_corners(x: float, y: float, yaw: float, length: float, width: float) -> np.ndarray:
    """Corners [4, 2] of a length x width box centred at (x, y) heading `yaw`: front-left,
    front-right, rear-right, rear-left (left/right as the ego frame's -y/+y)."""
    c, s = math.cos(yaw), math.sin(yaw)
    hl, hw = length / 2, width / 2
    local = np.array([[hl, -hw], [hl, hw], [-hl, hw], [-hl, -hw]])
    return local @ np.array([[c, -s], [s, c]]).T + np.array([x, y])


def rects_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test of two rectangles given as [4, 2] corners."""
    for poly in (a, b):
        for k in range(2):
            edge = poly[k + 1] - poly[k]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True
