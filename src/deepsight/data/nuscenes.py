"""nuScenes scenes as clips, for the open-loop planning protocol (`data=nuscenes`).

nuscenes-devkit is not a dependency: 1.2.0 pins numpy<2.0 and 1.1.x pins shapely<2,
matplotlib<3.6 and opencv-python, while this stack runs numpy 2 and
opencv-python-headless. So the devkit's own JSON tables are read directly (scene, sample,
sample_data, ego_pose, calibrated_sensor, sensor, sample_annotation, instance, category,
log under `<root>/<version>/`; keyframe JPEGs under `<root>/samples/CAM_*/`), with scipy's
`Rotation` for the quaternions (nuScenes writes them w, x, y, z).

Each scene is a clip (`NuScenesScene`, the `FrameSource` of deepsight.data.samples): its
frames are the scene's keyframes (samples, 2 Hz, so one frame per 0.5 s waypoint step:
`meta["hz"] = 2`), its `anno(frame)` a Bench2Drive-style record in the workbench's
conventions, its `image(camera, frame)` the keyframe's JPEG of the matching camera
(rgb_front -> CAM_FRONT, ...).

The conversion, once, here:

- Frames. nuScenes' global frame is right-handed (x east, y north, yaw counter-clockwise);
  the workbench's world is CARLA's left-handed one (y to the right of x, yaw clockwise,
  deepsight.geometry). So y -> -y and yaw -> -yaw for every position and heading (ego
  poses, boxes); then a left turn in nuScenes gives waypoints with y < 0 (left) in the
  ego frame, as in CARLA.
- Ego pose: the ego_pose of the sample's LIDAR_TOP keyframe (the protocol's; any other
  keyframe sensor when a sample has no lidar). Speed and acceleration: finite differences
  of the keyframe poses over their timestamps (`np.gradient`; the base tables carry no
  CAN bus data, and none is needed).
- Ego box: the protocol's 4.084 x 1.85 m, its centre 0.5 m ahead of the pose (ST-P3 / VAD),
  as `bounding_boxes[0]` (class `ego_vehicle`) and `meta["ego_box_offset"]`; the other
  boxes are the sample's annotations: `vehicle.*` -> `vehicle`, `human.pedestrian.*` ->
  `walker`, any other category keeps its name (an "other" obstacle, which neither
  convention's collision rate counts). nuScenes' size is (width, length, height):
  extents are (length, width, height) / 2.
- Command: nuScenes has no route. As VAD and UniAD do, the driving command comes from the
  recorded future: the lateral offset of the ego 3 s later (6 keyframes, the last one of a
  scene's end), >= 2 m to the right = turn right, <= -2 m = turn left, else straight.
  This is the benchmark's convention and leaks the future's direction, as the published
  protocol does.
- Target point (`x/y_target`, and the far command point): a fixed ego-frame point per
  command (`TARGETS`: 20 m ahead, or 10 m ahead and 10 m to the side of the turn), so it
  tells the model nothing the command does not already say (no distance, curvature or
  speed from the future).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from deepsight.cache import stable_hash
from deepsight.conventions import LEFT, RIGHT, STRAIGHT
from deepsight.data.clips import Clip, ClipError, ClipScan
from deepsight.data.nuscenes_splits import MINI_TRAIN, MINI_VAL, TRAIN, VAL
from deepsight.geometry import to_ego, to_world

TABLES = ("scene", "sample", "sample_data", "ego_pose", "calibrated_sensor", "sensor", "sample_annotation",
          "instance", "category", "log")
CAMERAS = {"rgb_front": "CAM_FRONT", "rgb_front_left": "CAM_FRONT_LEFT", "rgb_front_right": "CAM_FRONT_RIGHT",
           "rgb_back": "CAM_BACK", "rgb_back_left": "CAM_BACK_LEFT", "rgb_back_right": "CAM_BACK_RIGHT"}
HZ = 2  # keyframes
EGO_LENGTH, EGO_WIDTH, EGO_HEIGHT = 4.084, 1.85, 1.56  # the protocol's ego box (height: unused)
EGO_BOX_OFFSET = 0.5  # m, the ego box's centre ahead of the ego pose (ST-P3 / VAD)
COMMAND_STEPS = 6  # the command looks 3 s ahead, the protocol's horizon
COMMAND_LATERAL = 2.0  # m
TARGETS = {STRAIGHT: (20.0, 0.0), LEFT: (10.0, -10.0), RIGHT: (10.0, 10.0)}  # ego frame, y right
# nuscenes-devkit's named scene lists (deepsight.data.nuscenes_splits)
SPLITS = {"train": TRAIN, "val": VAL, "mini_train": MINI_TRAIN, "mini_val": MINI_VAL}
# The protocol's pairs: both lists' scenes are read, and the second one is the validation
# set (the clips' meta["split"], which deepsight.data.datamodule.split_clips follows
# instead of data.val_fraction): trainval = v1.0-trainval's 700 / 150, mini = v1.0-mini's 8 / 2
PROTOCOLS = {"trainval": ("train", "val"), "mini": ("mini_train", "mini_val")}


def yaw_of(quaternion: list[float]) -> float:
    """The yaw (rad, about z, counter-clockwise) of a nuScenes quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in quaternion)
    return float(Rotation.from_quat([x, y, z, w]).as_euler("zyx")[0])


def box_class(category: str) -> str:
    """The workbench class of a nuScenes category (samples.KINDS; others stay as they are)."""
    if category.startswith("vehicle."):
        return "vehicle"
    if category.startswith("human.pedestrian."):
        return "walker"
    return category


def command_of(future: np.ndarray) -> int:
    """The driving command from the ego-frame position [2] (x forward, y right) 3 s ahead."""
    if future[1] >= COMMAND_LATERAL:
        return RIGHT
    if future[1] <= -COMMAND_LATERAL:
        return LEFT
    return STRAIGHT


def load_tables(tables: Path) -> dict[str, list[dict[str, Any]]]:
    """Every table the reader needs, by name; a missing or broken file is named."""
    if not tables.is_dir():
        raise ClipError(f"{tables}: no such nuScenes version folder (data.root/data.version)")
    out = {}
    for name in TABLES:
        path = tables / f"{name}.json"
        try:
            out[name] = json.loads(path.read_text())
        except FileNotFoundError as e:
            raise ClipError(f"{path}: missing nuScenes table (a version folder holds "
                            f"{', '.join(t + '.json' for t in TABLES)})") from e
        except (OSError, ValueError) as e:
            raise ClipError(f"{path}: unreadable nuScenes table ({e})") from e
        if not isinstance(out[name], list):
            raise ClipError(f"{path}: expected a JSON list of records, got {type(out[name]).__name__}")
    return out


@dataclass
class NuScenesScene(Clip):
    """One scene: `path` is <root>/<version>/<scene name> (a name, not a folder), `annos`
    the converted keyframe records, `images` per frame the JPEG of each camera read."""

    annos: list[dict[str, Any]] = field(default_factory=list)
    images: list[dict[str, Path]] = field(default_factory=list)
    digest: str = ""

    def anno(self, frame: int) -> dict[str, Any]:
        self._check(frame)
        return self.annos[frame]

    def image_path(self, camera: str, frame: int) -> Path:
        self._check(frame)
        if camera not in self.images[frame]:
            raise ClipError(f"{self.path}: keyframe {frame} has no {CAMERAS.get(camera, camera)} image "
                            f"(camera {camera!r}; nuScenes cameras: {', '.join(CAMERAS)})")
        return self.images[frame][camera]

    def image(self, camera: str, frame: int) -> np.ndarray:
        p = self.image_path(camera, frame)
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if img is None:
            raise ClipError(f"{p}: missing or unreadable image (scene {self.name}, keyframe {frame})")
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)

    def fingerprint(self) -> str:
        """The scene's records (poses, boxes, image names): what clips_fingerprint keys on."""
        return self.digest


def _records(t: dict[str, list[dict[str, Any]]]) -> dict[str, dict[str, dict[str, Any]]]:
    return {name: {r["token"]: r for r in rows} for name, rows in t.items()}


def find_scenes(tables: str | Path, cameras: tuple[str, ...] = ()) -> ClipScan:
    """Every scene of a nuScenes version folder (`<root>/<version>`, images under `<root>`),
    converted (module docstring). A scene that lacks a keyframe pose or an image of a
    requested camera is returned among `rejected`, the file named."""
    tables = Path(tables)
    raw = load_tables(tables)
    by = _records(raw)
    root = tables.parent
    channel = {cs["token"]: by["sensor"][cs["sensor_token"]]["channel"] for cs in raw["calibrated_sensor"]}
    keyframes: dict[str, dict[str, dict[str, Any]]] = {}  # sample -> channel -> sample_data
    for sd in raw["sample_data"]:
        if sd.get("is_key_frame"):
            keyframes.setdefault(sd["sample_token"], {})[channel[sd["calibrated_sensor_token"]]] = sd
    boxes: dict[str, list[dict[str, Any]]] = {}
    for a in raw["sample_annotation"]:
        boxes.setdefault(a["sample_token"], []).append(a)
    unknown = [c for c in cameras if c not in CAMERAS]
    if unknown:
        raise ClipError(f"data.cameras: {unknown} have no nuScenes camera (known: {', '.join(CAMERAS)})")
    scenes, rejected = [], []
    for scene in sorted(raw["scene"], key=lambda s: s["name"]):
        path = tables / scene["name"]
        try:
            scenes.append(_scene(path, scene, by, keyframes, boxes, root, cameras))
        except ClipError as e:
            rejected.append((path, str(e)))
    return ClipScan(scenes, rejected)


def select_split(scan: ClipScan, split: str) -> ClipScan:
    """The scenes of a named split (`SPLITS`), or of a protocol pair (`PROTOCOLS`) with
    each scene's role in meta["split"] ("train" / "val"); a listed scene that is absent is
    an error naming it."""
    pair = PROTOCOLS.get(split)
    role = {} if pair is None else {**dict.fromkeys(SPLITS[pair[0]], "train"), **dict.fromkeys(SPLITS[pair[1]], "val")}
    names = set(role) if role else set(SPLITS[split])
    present = {c.name for c in scan.clips} | {Path(p).name for p, _ in scan.rejected}
    missing = sorted(names - present)
    if missing:
        shown = ", ".join(missing[:10]) + (f" and {len(missing) - 10} more" if len(missing) > 10 else "")
        raise ClipError(f"data.split={split}: {len(missing)} of its {len(names)} scenes are not in this nuScenes "
                        f"version: {shown}")
    clips = [c for c in scan.clips if c.name in names]
    for c in clips if role else ():
        c.meta["split"] = role[c.name]
    return ClipScan(clips, [(p, r) for p, r in scan.rejected if Path(p).name in names])


def _scene(path: Path, scene: dict[str, Any], by: dict[str, dict[str, dict[str, Any]]],
           keyframes: dict[str, dict[str, dict[str, Any]]], boxes: dict[str, list[dict[str, Any]]], root: Path,
           cameras: tuple[str, ...]) -> NuScenesScene:
    samples, token = [], scene["first_sample_token"]
    while token:
        if token not in by["sample"]:
            raise ClipError(f"{path}: sample {token} (sample.json) is missing")
        samples.append(by["sample"][token])
        token = samples[-1]["next"]
    poses, images = [], []
    for i, s in enumerate(samples):
        sds = keyframes.get(s["token"], {})
        sd = sds.get("LIDAR_TOP") or next(iter(sds.values()), None)
        if sd is None or sd["ego_pose_token"] not in by["ego_pose"]:
            raise ClipError(f"{path}: keyframe {i} (sample {s['token']}) has no ego pose (sample_data.json / "
                            "ego_pose.json)")
        pose = by["ego_pose"][sd["ego_pose_token"]]
        # nuScenes (right-handed, yaw counter-clockwise) -> the workbench's CARLA frame: y -> -y, yaw -> -yaw
        poses.append((float(pose["translation"][0]), -float(pose["translation"][1]), float(pose["translation"][2]),
                      -yaw_of(pose["rotation"])))
        frame_images = {cam: root / sds[ch]["filename"] for cam, ch in CAMERAS.items() if ch in sds}
        for cam in cameras:  # those the run reads must be there (a stat, not a decode)
            if cam not in frame_images:
                raise ClipError(f"{path}: keyframe {i} (sample {s['token']}) has no {CAMERAS[cam]} sample_data")
            if not frame_images[cam].is_file():
                raise ClipError(f"{frame_images[cam]}: missing image (scene {scene['name']}, keyframe {i}, "
                                f"{CAMERAS[cam]})")
        images.append(frame_images)
    xy = np.array([p[:2] for p in poses])
    ts = np.array([s["timestamp"] for s in samples], dtype=np.float64) * 1e-6
    if len(samples) > 1:
        vel = np.gradient(xy, ts, axis=0)
        acc = np.gradient(vel, ts, axis=0)
    else:
        vel = acc = np.zeros((1, 2))
    annos = []
    for i, ((x, y, z, yaw), s) in enumerate(zip(poses, samples, strict=True)):
        ahead = to_ego(xy[min(i + COMMAND_STEPS, len(samples) - 1)], x, y, yaw)
        command = command_of(ahead)
        target = to_world(np.array(TARGETS[command]), x, y, yaw)
        speed = float(np.hypot(*vel[i]))
        ego = {"class": "ego_vehicle", "id": "ego", "speed": speed,
               "location": [x + EGO_BOX_OFFSET * math.cos(yaw), y + EGO_BOX_OFFSET * math.sin(yaw), z],
               "rotation": [0.0, 0.0, math.degrees(yaw)], "extent": [EGO_LENGTH / 2, EGO_WIDTH / 2, EGO_HEIGHT / 2]}
        others = []
        for a in boxes.get(s["token"], []):
            category = by["category"][by["instance"][a["instance_token"]]["category_token"]]["name"]
            w, length, h = (float(v) for v in a["size"])
            others.append({"class": box_class(category), "category": category, "id": a["instance_token"],
                           "location": [float(a["translation"][0]), -float(a["translation"][1]),
                                        float(a["translation"][2])],
                           "rotation": [0.0, 0.0, -math.degrees(yaw_of(a["rotation"]))],
                           "extent": [length / 2, w / 2, h / 2]})
        annos.append({"x": x, "y": y, "theta": yaw, "speed": speed, "acceleration": [*acc[i].tolist(), 0.0],
                      "command_near": command, "command_far": command,
                      "x_target": float(target[0]), "y_target": float(target[1]),
                      "x_command_far": float(target[0]), "y_command_far": float(target[1]),
                      "timestamp": s["timestamp"], "sample_token": s["token"],
                      "bounding_boxes": [ego, *others]})
    log = by["log"].get(scene.get("log_token"), {})
    meta = {"hz": HZ, "ego_box_offset": EGO_BOX_OFFSET, "scenario": log.get("location") or scene["name"],
            "description": scene.get("description", "")}
    digest = stable_hash({"annos": annos, "images": [{c: p.name for c, p in f.items()} for f in images]}, 16)
    return NuScenesScene(path, len(samples), meta, annos=annos, images=images, digest=digest)
