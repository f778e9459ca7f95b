"""Conventions every layer shares, in the one low module they all import (sim, data,
targets, cot, model, metrics): the sample clock, the BEV class table and the CoT
vocabulary of docs/data_format.md. Nothing here imports the rest of the package.
"""

from __future__ import annotations

import numpy as np

# -- the clock: clips at 10 Hz, samples, waypoints, history and world targets 0.5 s apart
HZ = 10
STEP = 5  # frames in 0.5 s: the spacing of waypoints, history frames and world-target frames
DT = STEP / HZ  # s
WAYPOINTS = 4  # 2 s horizon


def frame_step(hz: float = HZ) -> int:
    """Frames in 0.5 s for a source recorded at `hz` (10 Hz clips: 5; nuScenes keyframes,
    2 Hz: 1)."""
    step = round(hz * DT)
    if step < 1 or abs(step - hz * DT) > 1e-6:
        raise ValueError(f"frames at {hz} Hz do not fall on the 0.5 s waypoint grid")
    return step


def history_frames(t: int, n: int = WAYPOINTS, pad: bool = True, step: int = STEP) -> list[int]:
    """The frames 0.5, 1.0, .. n*0.5 s before t (`step` frames per 0.5 s). With `pad`, those
    before the clip's start are its first frame (at a route start the ego has stood there):
    what the closed-loop agent sees in its first 2 s, so samples may start at frame 0."""
    frames = [t - step * k for k in range(1, n + 1)]
    return [max(0, f) for f in frames] if pad else frames


def constant_velocity(speed: float | np.ndarray, steps: int = WAYPOINTS, dt: float = DT) -> np.ndarray:
    """The constant-velocity baseline: straight ahead at the current speed, [.., steps, 2]."""
    speed = np.asarray(speed, dtype=np.float64)[..., None]
    t = dt * np.arange(1, steps + 1)
    return np.stack([speed * t, np.zeros_like(speed * t)], axis=-1)


# -- route commands: CARLA's RoadOption ids (the leaderboard's plan; samples' command_near/far)
VOID, LEFT, RIGHT, STRAIGHT, LANEFOLLOW, CHANGELEFT, CHANGERIGHT = -1, 1, 2, 3, 4, 5, 6


# -- bev_semantic classes (docs/data_format.md, "BEV conventions")
BEV_CLASSES: dict[int, str] = {
    0: "unlabeled",
    1: "road",
    2: "lane marking",
    3: "ego route",
    4: "ego",
    5: "vehicle",
    6: "walker",
    7: "emergency vehicle",
    8: "static obstacle (cone, barrier)",
    9: "traffic light red",
    10: "traffic light yellow",
    11: "traffic light green",
    12: "stop line / stop sign",
    13: "sidewalk / shoulder",
}
(UNLABELED, ROAD, MARKING, ROUTE, EGO_CLASS, VEHICLE, WALKER_CLASS, EMERGENCY_CLASS, OBSTACLE,
 LIGHT_RED, LIGHT_YELLOW, LIGHT_GREEN, STOP, SIDEWALK) = range(14)

# rgb_top_down colours per class (RGB). Fixed, not weather-dependent: the BEV is a
# world-model target and must not change with the look of the sky.
BEV_COLORS: dict[int, tuple[int, int, int]] = {
    UNLABELED: (24, 28, 24),
    ROAD: (105, 105, 108),
    MARKING: (235, 235, 235),
    ROUTE: (70, 100, 150),
    EGO_CLASS: (60, 220, 80),
    VEHICLE: (40, 110, 235),
    WALKER_CLASS: (235, 70, 220),
    EMERGENCY_CLASS: (245, 40, 40),
    OBSTACLE: (255, 150, 20),
    LIGHT_RED: (230, 0, 0),
    LIGHT_YELLOW: (250, 220, 0),
    LIGHT_GREEN: (0, 230, 90),
    STOP: (255, 255, 120),
    SIDEWALK: (160, 156, 146),
}

# -- the CoT vocabulary: scene-label cues and expert actions (docs/data_format.md).
# Long-tail cues need knowledge beyond lane following (rules, social convention, intent);
# they are listed in priority order: when several are present the first one leads the reasoning.
LONG_TAIL_CUES = (
    "emergency_vehicle", "walker_crossing", "red_light", "stop_sign", "lead_vehicle_braking",
    "cut_in", "construction_zone", "blocked_lane", "parked_obstacle",
)
CONTEXT_CUES = ("oncoming_traffic", "junction", "merging_traffic", "yellow_light", "green_light")
CUES = LONG_TAIL_CUES + CONTEXT_CUES
# the scene head's outputs (model.scene_head), in order: the cues and the expert's decision
# to slow or stop (Bench2Drive's should_brake); labels in deepsight.data.scene_facts
SCENE_FLAGS = (*CUES, "should_brake")
EXPERT_ACTIONS = (
    "follow_lane", "accelerate", "decelerate", "stop", "overtake_left", "overtake_right",
    "return_to_lane", "yield_emergency", "wait_gap", "turn_left", "turn_right",
    "lane_change_left", "lane_change_right",
)
