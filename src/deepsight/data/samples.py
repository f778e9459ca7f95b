"""Training samples from clips: history, current views, ego state, future waypoints.

A sample at frame t needs `history` frames before it and `future` frames after it, so
only those frames are indexed. Waypoints and history frames are 0.5 s apart: 5 frames of
a 10 Hz clip, 1 keyframe of a nuScenes scene (2 Hz): a source says its rate in
`meta["hz"]` (default 10, `source_step`). Every key is documented in
docs/data_format.md ("Training samples").
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from deepsight.conventions import HZ, WAYPOINTS, frame_step, history_frames
from deepsight.data.clips import Clip, ClipError
from deepsight.data.scene_facts import hazards as scene_hazards
from deepsight.data.scene_facts import scene_flags
from deepsight.geometry import box_corners, to_ego
from deepsight.metrics.open_loop import OTHER, VEHICLE, WALKER, FutureBoxes

LABELS = ("future", "expert_plan")


class FrameSource(Protocol):
    """What a sample reads frames from: a recorded `Clip`, or the closed-loop agent's live
    frames (`deepsight.data.live.LiveFrames`), which keep the same keys and images."""

    path: Any
    frames: int

    @property
    def name(self) -> str: ...

    def anno(self, frame: int) -> dict[str, Any]: ...

    def image(self, camera: str, frame: int) -> np.ndarray: ...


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


def source_step(clip: FrameSource) -> int:
    """Frames per 0.5 s of a frame source: from its `meta["hz"]` (10 Hz when it has none)."""
    meta = getattr(clip, "meta", None) or {}
    return frame_step(float(meta.get("hz", HZ)))


def index_samples(clips: Sequence[FrameSource], stride: int = 1, history: int | None = None,
                  future: int | None = None, waypoints: int = WAYPOINTS) -> list[SampleKey]:
    """Frames that have `history` frames before (0 with padded history; default 4 history
    steps) and `future` frames after them (default `waypoints` steps; a step is 0.5 s of
    the clip's frames, `source_step`)."""
    keys = []
    for ci, clip in enumerate(clips):
        step = source_step(clip)
        h = WAYPOINTS * step if history is None else history
        f = waypoints * step if future is None else future
        keys += [SampleKey(ci, t) for t in range(h, clip.frames - f, stride)]
    return keys


KINDS = {"vehicle": VEHICLE, "walker": WALKER}  # Bench2Drive classes; anything else counts as OTHER
NOT_OBSTACLES = {"traffic_light", "traffic_sign"}  # boxes nothing drives into


def motion_dropped(clip: str, frame: int, p: float) -> bool:
    """Whether `data.speed_dropout` hides this sample's ego motion: a fixed draw per
    (clip, frame), the same in every epoch and run, true for a share `p` of samples."""
    digest = hashlib.sha1(f"{clip}:{frame}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2**64 < p


class SampleBuilder:
    """Builds the sample dict of docs/data_format.md for a (clip, frame) key.

    yaw = theta + `theta_offset` (0 for embedded clips, which store the yaw itself, and for a
    downloaded Bench2Drive set, whose clips' reader has converted the compass already:
    deepsight.data.bench2drive). With `vision` (a cache of the frozen vision tower's
    outputs) a sample carries `image_embeds` instead of images.

    `labels`: "future" = the ego's recorded positions 0.5 .. 2.0 s later; "expert_plan" =
    the expert's planned positions at this frame (anno `expert_plan`), which is what the
    expert hands the follower and, on frames collected with DART noise, the recovery
    rather than the perturbed path. `pad_history`: history before the clip's first frame
    repeats it (`history_frames`); the past waypoints then sit at the origin.
    `with_targets=False` builds the model input only (the closed-loop agent).
    `future_boxes`: samples also carry the other agents' boxes at each waypoint time
    (`FutureBoxes`, for the open-loop collision rate; validation only). `waypoints`: how
    many future positions a label holds (`data.waypoints`: 4 = 2 s; nuScenes' protocol 6).
    """

    def __init__(
        self,
        clips: Sequence[FrameSource],
        cameras: Sequence[str],
        history_camera: str = "rgb_front",
        world_targets: WorldTargetSource | None = None,
        cot: CotSource | None = None,
        cot_enabled: bool = False,
        theta_offset: float = 0.0,
        vision: VisionSource | None = None,
        load_images: bool = True,
        labels: str = "future",
        pad_history: bool = False,
        with_targets: bool = True,
        future_boxes: bool = False,
        speed_dropout: float = 0.0,
        waypoints: int = WAYPOINTS,
        hazards: bool = False,
        scene: bool = False,
        hazard_headway_s: float = 0.0,
    ):
        if labels not in LABELS:
            raise ValueError(f"data.labels={labels!r}: expected one of {LABELS}")
        if not 0.0 <= speed_dropout <= 1.0:
            raise ValueError(f"data.speed_dropout={speed_dropout}: must be in [0, 1]")
        self.speed_dropout = speed_dropout
        if hazard_headway_s < 0:
            raise ValueError(f"data.hazard_headway_s={hazard_headway_s}: must be >= 0 (0 = the fixed range)")
        self.hazards, self.scene, self.hazard_headway_s = hazards, scene, float(hazard_headway_s)
        self.waypoints = waypoints
        self.labels, self.pad_history, self.with_targets = labels, pad_history, with_targets
        self.with_future_boxes = future_boxes
        self.clips = list(clips)
        self.cameras = list(cameras)
        self.history_camera = history_camera
        self.world_targets = world_targets
        self.cot = cot
        self.cot_enabled = cot_enabled
        self.theta_offset = theta_offset
        self.vision = vision
        self.load_images = load_images and vision is None

    def pose(self, clip: Clip, frame: int) -> tuple[float, float, float]:
        a = clip.anno(frame)
        try:
            return float(a["x"]), float(a["y"]), float(a["theta"]) + self.theta_offset
        except KeyError as e:
            raise ClipError(f"{clip.path}/anno/{frame:05d}.json.gz: missing key {e}") from e

    def __call__(self, key: SampleKey) -> dict[str, Any]:
        clip, t = self.clips[key.clip], key.frame
        a = clip.anno(t)
        x, y, yaw = self.pose(clip, t)
        hist = history_frames(t, WAYPOINTS, self.pad_history, source_step(clip))
        past = np.array([self.pose(clip, f)[:2] for f in hist])
        try:
            acc_world = np.asarray(a["acceleration"], dtype=np.float64)[:2]
            target = np.array([a["x_target"], a["y_target"]], dtype=np.float64)
            far = np.array([a["x_command_far"], a["y_command_far"]], dtype=np.float64)
            speed, command, command_far = float(a["speed"]), int(a["command_near"]), int(a["command_far"])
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
            "far_point": to_ego(far, x, y, yaw).astype(np.float32),  # the route ~50 m ahead
            "command_far": command_far,
            "past_waypoints": to_ego(past, x, y, yaw).astype(np.float32),  # [4, 2]
        }
        if self.speed_dropout and self.with_targets and motion_dropped(clip.name, t, self.speed_dropout):
            # the ego's own motion hidden (ChauffeurNet's past-motion dropout): the policy
            # must read it, and whether to go, from the images instead of repeating it
            sample["speed"] = 0.0
            sample["acceleration"] = np.zeros(2, np.float32)
            sample["past_waypoints"] = np.zeros_like(sample["past_waypoints"])
        if self.with_targets:
            sample["waypoints"] = self._waypoints(clip, t, a, (x, y, yaw))  # [waypoints, 2]
        if self.with_targets and self.hazards:  # the hazard head's target (deepsight.data.scene_facts)
            try:
                sample["hazards"] = scene_hazards(clip, t, self.hazard_headway_s)
            except (KeyError, IndexError, TypeError) as e:
                raise ClipError(f"{clip.path}/anno/{t:05d}.json.gz: bounding_boxes lack {e} (the hazard head's "
                                "labels need the ego box first, location, rotation)") from e
        if self.with_targets and self.scene:  # the scene head's target (deepsight.data.scene_facts)
            try:
                sample["scene"] = scene_flags(clip, t)
            except (KeyError, TypeError) as e:
                raise ClipError(f"{clip.path}/anno/{t:05d}.json.gz: {e} (the scene head's labels need "
                                "scene_labels.cues and should_brake)") from e
        if self.with_targets and self.with_future_boxes:
            sample["future_boxes"] = self.future_boxes(clip, t, a, (x, y, yaw))
        if self.load_images:
            sample["images"] = np.stack([clip.image(cam, t) for cam in self.cameras])  # [V, H, W, 3]
            sample["history"] = np.stack([clip.image(self.history_camera, f) for f in hist])  # [4, H, W, 3]
        if self.vision is not None:
            sample["image_embeds"] = self.vision.get(clip, t)  # [(V + 4) * tokens, hidden]
        if self.with_targets and self.world_targets is not None:
            sample["world_target"] = self.world_targets.get(clip, t)
        if self.with_targets and self.cot_enabled:
            sample["cot"] = self.cot.get(clip, t) if self.cot is not None else None
        return sample

    def motion(self, key: SampleKey) -> tuple[float, np.ndarray]:
        """(speed, label waypoints [4, 2]) of a sample from its annotations alone (no
        images): what sample weighting (`deepsight.data.balance`) looks at."""
        clip, t = self.clips[key.clip], key.frame
        a = clip.anno(t)
        try:
            speed = float(a["speed"])
        except KeyError as e:
            raise ClipError(f"{clip.path}/anno/{t:05d}.json.gz: missing key {e}") from e
        return speed, self._waypoints(clip, t, a, self.pose(clip, t))

    def future_boxes(self, clip: FrameSource, t: int, a: dict[str, Any],
                     pose: tuple[float, float, float]) -> FutureBoxes:
        """Every annotated agent but the ego (vehicles, walkers, static props) at t + 0.5 s
        .. t + waypoints x 0.5 s, as corners in the ego frame at t; the ego's size from its own
        box, and its centre `meta["ego_box_offset"]` metres ahead of the pose (nuScenes' 0.5 m;
        0 for clips without it)."""
        step = source_step(clip)
        offset = float((getattr(clip, "meta", None) or {}).get("ego_box_offset", 0.0))
        try:
            ego = a["bounding_boxes"][0]
            size = (2 * float(ego["extent"][0]), 2 * float(ego["extent"][1]))
            corners, kinds = [], []
            for k in range(1, self.waypoints + 1):
                fa = clip.anno(t + step * k)
                boxes = [*fa["bounding_boxes"][1:], *(fa.get("static_props") or [])]
                boxes = [b for b in boxes if b.get("class") not in NOT_OBSTACLES]
                c = [box_corners(float(b["location"][0]), float(b["location"][1]), np.radians(float(b["rotation"][2])),
                                 2 * float(b["extent"][0]), 2 * float(b["extent"][1])) for b in boxes]
                corners.append(to_ego(np.array(c).reshape(-1, 2), *pose).reshape(-1, 4, 2))
                kinds.append(np.array([KINDS.get(b.get("class"), OTHER) for b in boxes], dtype=np.int64))
        except (KeyError, IndexError, TypeError) as e:
            raise ClipError(f"{clip.path}/anno around frame {t:05d}: bounding_boxes lack {e} "
                            "(the open-loop collision rate needs ego box first, location, rotation, extent)") from e
        return FutureBoxes(tuple(corners), tuple(kinds), size, offset)

    def _waypoints(self, clip: FrameSource, t: int, a: dict[str, Any], pose: tuple[float, float, float]) -> np.ndarray:
        if self.labels == "expert_plan":
            plan = a.get("expert_plan")
            if plan is None:
                raise ClipError(f"{clip.path}/anno/{t:05d}.json.gz: no 'expert_plan' (data.labels=expert_plan needs "
                                "clips collected by this version: python -m deepsight.sim.collect)")
            wp = np.asarray(plan, dtype=np.float32)
            if wp.shape != (self.waypoints, 2):
                raise ClipError(f"{clip.path}/anno/{t:05d}.json.gz: 'expert_plan' has shape {wp.shape}, "
                                f"expected ({self.waypoints}, 2)")
            return wp
        step = source_step(clip)
        fut = np.array([self.pose(clip, t + step * k)[:2] for k in range(1, self.waypoints + 1)])
        return to_ego(fut, *pose).astype(np.float32)
