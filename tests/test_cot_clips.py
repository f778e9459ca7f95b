"""Small clips in the Bench2Drive layout (docs/data_format.md) for the CoT tests, and
checks that they hold to the clip contract and read back as the pipeline expects."""

from __future__ import annotations

import gzip
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from deepsight.cot.pipeline import clip_fingerprint, clip_hz, frame_contexts
from deepsight.data.clips import open_clip
from tests.conftest import shared_path


def write_clip(
    root: Path,
    name: str = "HardBreakRoute_Embedded_Route2100_Weather3",
    speeds: list[float] | None = None,
    cues: list[list[str]] | None = None,
    actions: list[str] | None = None,
    thetas: list[float] | None = None,
    details: list[dict] | None = None,
    scene_labels: bool = True,
    command: int = 4,
) -> Path:
    """A clip with one anno per speed (10 Hz), a tiny distinct front JPEG per frame, and
    (embedded-world extra) `scene_labels` with the given cues / expert actions."""
    speeds = speeds if speeds is not None else [5.0] * 8
    n = len(speeds)
    cues = cues if cues is not None else [[] for _ in range(n)]
    actions = actions if actions is not None else ["follow_lane"] * n
    thetas = thetas if thetas is not None else [0.0] * n
    clip = root / name
    (clip / "anno").mkdir(parents=True)
    (clip / "camera" / "rgb_front").mkdir(parents=True)
    x = 0.0
    for i, v in enumerate(speeds):
        x += v / 10
        th = thetas[i]
        anno = {
            "x": x, "y": 0.0, "theta": th, "speed": v,
            "acceleration": [0.0, 0.0, 0.0], "angular_velocity": [0.0, 0.0, 0.0],
            "throttle": 0.3, "steer": 0.0, "brake": 0.0, "reverse": False,
            "x_command_far": x + 50, "y_command_far": 0.0, "command_far": command,
            "x_command_near": x + 20, "y_command_near": 0.0, "command_near": command,
            "x_target": x + 20, "y_target": 0.0, "next_command": command,
            "should_brake": 0, "only_ap_brake": 0, "weather": 3, "sensors": {},
            "bounding_boxes": [{
                "class": "ego_vehicle", "id": 0, "type_id": "vehicle.lincoln.mkz_2020",
                "location": [x, 0.0, 0.0], "rotation": [0.0, 0.0, float(np.degrees(th))],
                "center": [x, 0.0, 0.75], "extent": [2.4, 1.0, 0.75], "speed": v, "distance": 0.0,
                "world2ego": np.eye(4).tolist(),
            }],
        }
        if scene_labels:
            anno["scene_labels"] = {"scenario": name.split("_")[0], "cues": cues[i],
                                    "expert_action": actions[i], "details": details[i] if details else {}}
        with gzip.open(clip / "anno" / f"{i:05d}.json.gz", "wt") as f:
            json.dump(anno, f)
        img = np.full((16, 32, 3), (i * 37) % 256, np.uint8)
        img[:, : i % 32] = 255  # frames differ, so a test can tell which one was sent
        ok, jpg = cv2.imencode(".jpg", img)
        assert ok
        (clip / "camera" / "rgb_front" / f"{i:05d}.jpg").write_bytes(jpg.tobytes())
    (clip / "meta.json").write_text(json.dumps({"scenario": name.split("_")[0], "hz": 10, "frames": n}))
    return clip


def test_written_clip_holds_to_the_bench2drive_contract(tmp_path: Path) -> None:
    tool = shared_path("tools", "b2d_contract.py")
    clip = write_clip(tmp_path, speeds=[3.0] * 12)
    out = subprocess.run([sys.executable, str(tool), "clip", str(clip), "--cameras", "front"],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stdout


def test_contexts_carry_the_speed_and_yaw_history(tmp_path: Path) -> None:
    speeds = [float(i) for i in range(30)]
    thetas = [0.01 * i for i in range(30)]
    clip = write_clip(tmp_path, speeds=speeds, thetas=thetas)
    opened = open_clip(clip)
    assert opened.frames == 30 and clip_hz(opened) == 10.0
    ctx0, ctx25 = frame_contexts(opened, [0, 25], history_s=2.0)
    assert ctx0.history_speeds == [0.0]  # the clip start has no history
    assert ctx25.history_speeds == [float(i) for i in range(5, 26)]  # 2 s at 10 Hz, then t
    assert ctx25.history_thetas == thetas[5:26]
    assert ctx25.anno["speed"] == 25.0
    assert ctx25.image_bytes() == (clip / "camera" / "rgb_front" / "00025.jpg").read_bytes()


def test_fingerprint_changes_when_the_clip_is_recollected(tmp_path: Path) -> None:
    a = write_clip(tmp_path / "a", speeds=[1.0] * 5)
    b = write_clip(tmp_path / "b", speeds=[1.0] * 6)
    assert clip_fingerprint(a) != clip_fingerprint(b)
    assert clip_fingerprint(a) == clip_fingerprint(write_clip(tmp_path / "c", speeds=[1.0] * 5))
