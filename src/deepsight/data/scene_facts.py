"""Facts a policy must react to, read from a frame's annotations (privileged: for labels
and probes, never for the model's input).

`agent_ahead`: an agent (vehicle, walker or static prop) in the ego lane ahead;
`red_light`: the light that governs the ego is red. `hazards` bundles both as the
target of the hazard head (`model.hazard_head`), an auxiliary perception loss; the
linear probe (`deepsight.drive.vision_probe`) asks the same questions of the frozen
tower's tokens. `scene_flags`: the frame's scene cues (the ones its CoT text is written
from: long-tail events and context) and the expert's braking decision (`should_brake`),
the target of the scene head (`model.scene_head`).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from deepsight.conventions import CUES
from deepsight.geometry import to_ego

LANE_HALF_WIDTH = 1.6  # m either side of the ego's heading line
HAZARD_AHEAD_M = 15.0  # the hazard head's "agent ahead" range (the probe's default)
LIGHT_AHEAD_M = 25.0  # the hazard head's red-light range
HAZARDS = ("agent_ahead", "red_light")  # the hazard head's outputs, in order


class Annotated(Protocol):
    def anno(self, frame: int) -> dict[str, Any]: ...


def agent_ahead(clip: Annotated, frame: int, ahead: float) -> bool:
    """An annotated agent's centre in the ego lane between 2 m and `ahead` m ahead."""
    a = clip.anno(frame)
    ego = a["bounding_boxes"][0]
    x, y, yaw = float(ego["location"][0]), float(ego["location"][1]), np.radians(float(ego["rotation"][2]))
    boxes = [*a["bounding_boxes"][1:], *(a.get("static_props") or [])]
    pts = np.array([b["location"][:2] for b in boxes if b.get("class") not in ("traffic_light", "traffic_sign")])
    if not len(pts):
        return False
    e = to_ego(pts, x, y, yaw)
    return bool(((e[:, 0] > 2.0) & (e[:, 0] < ahead) & (np.abs(e[:, 1]) < LANE_HALF_WIDTH)).any())


def red_light(clip: Annotated, frame: int, ahead: float) -> bool | None:
    """The light that affects the ego within `ahead` m is red (True) or green (False);
    None without one (or yellow)."""
    for b in clip.anno(frame)["bounding_boxes"]:
        if b.get("class") == "traffic_light" and b.get("affects_ego") and float(b.get("distance", 1e9)) <= ahead:
            return {"red": True, "green": False}.get(str(b.get("state")))
    return None


def hazard_range(speed: float, headway_s: float = 0.0) -> float:
    """The hazard head's "agent ahead" range in m: HAZARD_AHEAD_M, or where farther the
    distance the ego covers in `headway_s` at `speed` (`data.hazard_headway_s`; 0 = off):
    15 m is under 2 s at 8 m/s."""
    return max(HAZARD_AHEAD_M, headway_s * max(speed, 0.0))


def hazards(clip: Annotated, frame: int, headway_s: float = 0.0) -> np.ndarray:
    """The hazard head's target [len(HAZARDS)] in {0, 1}: an agent in the ego lane within
    `hazard_range` (the annotation's `speed` times `headway_s`, at least HAZARD_AHEAD_M),
    a red light within LIGHT_AHEAD_M."""
    ahead = hazard_range(float(clip.anno(frame)["speed"]), headway_s) if headway_s else HAZARD_AHEAD_M
    return np.array([agent_ahead(clip, frame, ahead), red_light(clip, frame, LIGHT_AHEAD_M) is True],
                    dtype=np.float32)


def scene_flags(clip: Annotated, frame: int) -> np.ndarray:
    """The scene head's target [len(SCENE_FLAGS)] in {0, 1}: which of the scene cues the
    annotation's `scene_labels.cues` names (the expert's view of the scene: a walker
    crossing, a lead braking, a cut-in, oncoming traffic, a junction, ...) and whether the
    expert's decision is to slow or stop (`should_brake`, Bench2Drive's key). A policy that
    copies the ego's speed learns the scene from these, not only from the speed it drives."""
    a = clip.anno(frame)
    cues = a["scene_labels"]["cues"]
    unknown = sorted(set(cues) - set(CUES))
    if unknown:
        raise KeyError(f"scene_labels.cues {unknown} (known: {list(CUES)})")
    return np.array([c in cues for c in CUES] + [bool(a["should_brake"])], dtype=np.float32)
