"""Live frames: what the agent has seen so far, in the shape of a recorded clip.

The closed-loop agent builds its model input with the training code itself
(`deepsight.data.samples.SampleBuilder`), fed by `LiveFrames` instead of a `Clip`: the
same annotation keys (written by the clip writer's own `ego_fields`), the same camera
folder names and the same image round trip.

The JPEG round trip: training images were written as JPEG (quality in the clips'
meta.json, 85 by default) and decoded by OpenCV; a live image is encoded and decoded the
same way (`cv2.imencode` with the run's recorded quality, `cv2.imdecode`), so a live
sample equals the recorded one bit for bit (the test drives a recorded route again and
compares). A run whose clips had no recorded quality (a Bench2Drive set) gets the raw
render, and says so in `LiveFrames.jpeg_quality = None`.

`LiveVision` is the live counterpart of the vision-feature cache: the frozen tower's
output per (camera, frame), computed once (the history frames of a replan are earlier
replans' front images) and rounded to float16 as the training cache stores them.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from deepsight.conventions import STEP, WAYPOINTS, history_frames
from deepsight.sim.clip_writer import FOLDERS, ego_fields
from deepsight.sim.state import Observation

SENSOR_OF = {folder: sensor for sensor, folder in FOLDERS.items()}  # rgb_front -> CAM_FRONT
KEEP = WAYPOINTS * STEP  # frames of history a sample reaches back


class LiveFrames:
    """A `FrameSource` (deepsight.data.samples) over the frames of the route being driven.

    `add(obs)` records a step's annotation and the images of `cameras` (clip folder names,
    e.g. rgb_front); frames older than the history a sample needs are dropped.
    """

    def __init__(self, cameras: Sequence[str], history_camera: str, jpeg_quality: int | None = 85,
                 name: str = "live"):
        unknown = [c for c in [*cameras, history_camera] if c not in SENSOR_OF]
        if unknown:
            raise ValueError(f"live frames: unknown camera folder(s) {unknown}; known: {sorted(SENSOR_OF)}")
        self.cameras, self.history_camera = list(cameras), history_camera
        self.jpeg_quality = jpeg_quality
        self.path = Path(f"<{name}>")
        self.frames = 0
        self._anno: dict[int, dict[str, Any]] = {}
        self._raw: dict[tuple[str, int], np.ndarray] = {}
        self._images: dict[tuple[str, int], np.ndarray] = {}

    @property
    def name(self) -> str:
        return self.path.name.strip("<>")

    @property
    def sensors(self) -> set[str]:
        """The world's sensor names these frames need."""
        return {SENSOR_OF[c] for c in [*self.cameras, self.history_camera]}

    def add(self, obs: Observation) -> int:
        """Record `obs` as the next frame; returns its index."""
        t = self.frames
        if obs.frame != t:
            raise ValueError(f"live frames: got observation frame {obs.frame}, expected {t} (call reset per route)")
        self._anno[t] = ego_fields(obs)
        for cam in dict.fromkeys([*self.cameras, self.history_camera]):
            img = obs.images.get(SENSOR_OF[cam])
            if img is None:
                raise KeyError(f"live frames: the observation has no {SENSOR_OF[cam]} image (the agent must ask "
                               f"the world for it); it has {sorted(obs.images)}")
            self._raw[(cam, t)] = img
        self.frames = t + 1
        old = t - KEEP
        for key in [k for k in self._raw if k[1] < old or (k[1] < t and k[0] != self.history_camera)]:
            self._raw.pop(key)
            self._images.pop(key, None)
        for f in [f for f in self._anno if f < old]:
            self._anno.pop(f)
        return t

    def anno(self, frame: int) -> dict[str, Any]:
        if frame not in self._anno:
            raise KeyError(f"live frames: frame {frame} is not kept (have {min(self._anno)}..{max(self._anno)})")
        return self._anno[frame]

    def image(self, camera: str, frame: int) -> np.ndarray:
        """RGB uint8 [H, W, 3], through the training images' JPEG round trip."""
        key = (camera, frame)
        if key not in self._images:
            if key not in self._raw:
                raise KeyError(f"live frames: no {camera} image at frame {frame}")
            self._images[key] = jpeg_round_trip(self._raw[key], self.jpeg_quality)
        return self._images[key]


def jpeg_round_trip(rgb: np.ndarray, quality: int | None) -> np.ndarray:
    """Encode and decode as the clip writer and reader do (RGB in, RGB out)."""
    if quality is None:
        return rgb
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise ValueError("live frames: JPEG encoding failed")
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


class LiveVision:
    """A `VisionSource` for live frames: `get(frames, t)` -> image_embeds
    [(V + history) * tokens, hidden], the images not yet encoded in one tower call."""

    def __init__(self, model: Any, processor: Any, cameras: Sequence[str], history_camera: str,
                 pad_history: bool = True):
        self.model, self.processor = model, processor
        self.cameras, self.history_camera = list(cameras), history_camera
        self.history, self.pad_history = model.cfg.model.history_frames, pad_history
        self._embeds: dict[tuple[str, int], torch.Tensor] = {}
        self.images_encoded = 0

    def reset(self) -> None:
        self._embeds.clear()

    def order(self, t: int) -> list[tuple[str, int]]:
        """The processor's image order: cameras at t, then the history camera back in time."""
        return [(c, t) for c in self.cameras] + [
            (self.history_camera, f) for f in history_frames(t, self.history, self.pad_history)]

    @torch.no_grad()
    def get(self, frames: LiveFrames, t: int) -> torch.Tensor:
        order = self.order(t)
        todo = list(dict.fromkeys(k for k in order if k not in self._embeds))
        if todo:
            imgs = np.stack([frames.image(c, f) for c, f in todo])
            pix, grid = self.processor.image_patches(imgs)
            e = self.model.encode_images(pix, grid)
            e = e.reshape(len(todo), -1, e.shape[-1]).to(torch.float16).float()  # as the cache stores them
            for k, v in zip(todo, e, strict=True):
                self._embeds[k] = v
            self.images_encoded += len(todo)
        for k in [k for k in self._embeds if k[1] < t - KEEP]:
            self._embeds.pop(k)
        return torch.cat([self._embeds[k] for k in order])
