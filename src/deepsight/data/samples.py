"""Training samples from clips: history, current views, ego state, future waypoints.

A sample at frame t needs `history` frames before it and `future` frames after it (both
at 10 Hz), so only those frames are indexed. Every key is documented in
docs/data_format.md ("Training samples").
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from deepsight.data.clips import Clip, ClipError

STEP = 5  # 0.5 s at 10 Hz: the spacing of waypoints, history frames and world-target frames
WAYPOINTS = 4  # 2 s horizon


class WorldTargetSource(Protocol):
    def get(self, clip: Clip, frame: int) -> torch.Tensor: ...


class CotSource(Protocol):
    def get(self, clip: Clip, frame: int) -> str | None: ...


class VisionSource(Protocol):
    def get(self, clip: Clip, frame: int) -> torch.Tensor: ...


@dataclass(frozen=True)
class SampleKey:
    clip: int  # index into the clip list
    frame: int


def to_ego(points: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    """World points [..., 2] into the ego frame at (x, y, yaw): x forward, y right."""
    c, s = np.cos(yaw), np.sin(yaw)
    d = np.asarray(points, dtype=np.float64) - np.array([x, y])
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def index_samples(clips: Sequence[Clip], stride: int = 1, history: int = WAYPOINTS * STEP,
                  future: int = WAYPOINTS * STEP) -> list[SampleKey]:
    """Frames that have `history` frames before and `future` frames after them."""
    keys = []
    for ci, clip in enumerate(clips):
        keys += [SampleKey(ci, t) for t in range(history, clip.frames - future, stride)]
    return keys


class SampleBuilder:
    """Builds the sample dict of docs/data_format.md for a (clip, frame) key.

    yaw = theta + `yaw_offset` (0 for embedded clips, which store the yaw itself; a dataset
    whose theta is a compass heading configures it). With `vision` (a cache of the frozen
    vision tower's outputs) a sample carries `image_embeds` instead of images.
    """

    def __init__(
        self,
        clips: Sequence[Clip],
        cameras: Sequence[str],
        history_camera: str = "rgb_front",
        world_targets: WorldTargetSource | None = None,
        cot: CotSource | None = None,
        cot_enabled: bool = False,
        yaw_offset: float = 0.0,
        vision: VisionSource | None = None,
        load_images: bool = True,
    ):
        self.clips = list(clips)
        self.cameras = list(cameras)
        self.history_camera = history_camera
        self.world_targets = world_targets
        self.cot = cot
        self.cot_enabled = cot_enabled
        self.yaw_offset = yaw_offset
        self.vision = vision
        self.load_images = load_images and vision is None

    def pose(self, clip: Clip, frame: int) -> tuple[float, float, float]:
        a = clip.anno(frame)
        try:
            return float(a["x"]), float(a["y"]), float(a["theta"]) + self.yaw_offset
        except KeyError as e:
            raise ClipError(f"{clip.path}/anno/{frame:05d}.json.gz: missing key {e}") from e

    def __call__(self, key: SampleKey) -> dict[str, Any]:
        clip, t = self.clips[key.clip], key.frame
        a = clip.anno(t)
        x, y, yaw = self.pose(clip, t)
        fut = np.array([self.pose(clip, t + STEP * k)[:2] for k in range(1, WAYPOINTS + 1)])
        past = np.array([self.pose(clip, t - STEP * k)[:2] for k in range(1, WAYPOINTS + 1)])
        try:
            acc_world = np.asarray(a["acceleration"], dtype=np.float64)[:2]
            target = np.array([a["x_target"], a["y_target"]], dtype=np.float64)
            speed, command = float(a["speed"]), int(a["command_near"])
        except KeyError as e:
            raise ClipError(f"{clip.path}/anno/{t:05d}.json.gz: missing key {e}") from e
        c, s = np.cos(yaw), np.sin(yaw)
        sample: dict[str, Any] = {
            "clip": clip.name,
            "frame": t,
            "speed": speed,
            "acceleration": np.array([c * acc_world[0] + s * acc_world[1], -s * acc_world[0] + c * acc_world[1]],
                                     dtype=np.float32),
            "target_point": to_ego(target, x, y, yaw).astype(np.float32),
            "command": command,
            "waypoints": to_ego(fut, x, y, yaw).astype(np.float32),  # [4, 2]
            "past_waypoints": to_ego(past, x, y, yaw).astype(np.float32),  # [4, 2]
        }
        if self.load_images:
            sample["images"] = np.stack([clip.image(cam, t) for cam in self.cameras])  # [V, H, W, 3]
            sample["history"] = np.stack(
                [clip.image(self.history_camera, t - STEP * k) for k in range(1, WAYPOINTS + 1)])  # [4, H, W, 3]
        if self.vision is not None:
            sample["image_embeds"] = self.vision.get(clip, t)  # [(V + 4) * tokens, hidden]
        if self.world_targets is not None:
            sample["world_target"] = self.world_targets.get(clip, t)
        if self.cot_enabled:
            sample["cot"] = self.cot.get(clip, t) if self.cot is not None else None
        return sample


def constant_velocity(speed: float | np.ndarray, steps: int = WAYPOINTS, dt: float = 0.5) -> np.ndarray:
    """The constant-velocity baseline: straight ahead at the current speed, [.., steps, 2]."""
    speed = np.asarray(speed, dtype=np.float64)[..., None]
    t = dt * np.arange(1, steps + 1)
    return np.stack([speed * t, np.zeros_like(speed * t)], axis=-1)
