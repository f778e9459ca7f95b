"""A downloaded Bench2Drive set (mini / base / full) in the workbench's conventions.

The one place a raw Bench2Drive annotation is converted (`to_workbench`). The clip reader
applies it when the data config says the clips are Bench2Drive's (`data.format=bench2drive`:
`open_clip(path, cameras, fmt="bench2drive")` returns a `Bench2DriveClip`, whose
`anno(frame)` is the converted record); every consumer (samples, world targets, label
statistics) reads that. Embedded clips are written in the workbench's conventions and are
read as they are.

The conversion, from first principles:

- CARLA's world is left-handed with z up: x forward (east on a map), y to the right of x
  (south), so a positive yaw turns +x toward +y, clockwise seen from above. The
  workbench's world is that very frame (deepsight.geometry: the ego's y is its x turned by
  +90 degrees, i.e. to the right; the embedded world is CARLA's frame, deepsight.sim.state).
  So positions (`x, y`, the route points `x/y_target`, `x/y_command_near/far`, box
  `location` and `center`), world vectors (`acceleration`) and box yaws (`rotation[2]`,
  CARLA's actor yaw in degrees) carry over unchanged: no axis is flipped. (Bench2DriveZoo's
  converter negates y because nuScenes-style models are right-handed; ours is not.)
- The ego's `theta` is not a yaw but CARLA's IMU compass: 0 = north = CARLA -y, growing
  clockwise, so east (+x) is pi/2. Yaw is 0 along +x and also grows clockwise, so the two
  differ by a constant, fixed by one direction: +x has compass pi/2 and yaw 0, hence
  yaw = compass - pi/2 (`geometry.compass_to_yaw`, wrapped to [-pi, pi)). Checks: north
  (-y) is compass 0 and yaw -pi/2, the direction of -y; south (+y) is compass pi and yaw
  pi/2. (Bench2DriveZoo's right-handed yaw, pi/2 - theta, is minus this one.)

The quirks of real clips, each handled and counted in the clip's `ClipAudit`, never
silently:

- `bounding_boxes[0]` is always the `ego_vehicle`: it stays element 0, which is where
  samples read the ego's size and from where on they take obstacles (`[1:]`), so the ego
  never becomes an obstacle of its own sample. A frame whose first box is not the ego is a
  bad frame; a further `ego_vehicle` box is dropped and counted (`extra_ego_boxes`).
- The compass is NaN on some frames (CARLA's IMU right after spawn): such a frame takes
  the compass of the previous valid frame; frames before the first valid one take the
  first valid one (the car stands at its spawn pose). Counted: `nan_compass`. A clip with
  no valid compass at all is an error.
- Static vehicles (`state: static`, parked cars) have no meaningful speed: their `speed`
  is set to 0 and their pose held at the pose of their first sighting in the clip
  (counted: `static_vehicles`; sightings where the recorded pose had moved more than
  `STATIC_TOLERANCE_M`: `static_moved`).
- Bench2Drive's box classes are the workbench's own (`vehicle`, `walker`,
  `traffic_light`, `traffic_sign`: deepsight.data.samples.KINDS / NOT_OBSTACLES); any
  other class is counted in `other_classes` and counts as an "other" obstacle.
- A missing or unreadable annotation, or a missing or corrupt JPEG of a camera the run
  reads (no JPEG start/end marker: a truncated download), makes the frame bad
  (`bad_frames`, with the reason). `deepsight.prepare` raises naming the clip and frame,
  or with `data.skip_bad_frames=true` drops every sample that needs a bad frame and
  counts them.
"""

from __future__ import annotations

import json
import logging
import math
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from deepsight.atomic import write_text_atomic
from deepsight.cache import clip_fingerprint, stable_hash
from deepsight.conventions import STEP, WAYPOINTS, history_frames
from deepsight.data.clips import Clip, ClipError, _cached_anno, read_anno, read_meta
from deepsight.geometry import compass_to_yaw

log = logging.getLogger(__name__)

EGO = "ego_vehicle"
CLASSES = ("vehicle", "walker", "traffic_light", "traffic_sign")  # after element 0, the ego
STATIC_TOLERANCE_M = 0.1  # a parked car recorded farther than this from its held pose is counted
POSE_KEYS = ("x", "y", "theta", "bounding_boxes")  # what a frame cannot do without
FRAME = re.compile(r"^(\d{5})\.json\.gz$")


@dataclass
class ClipAudit:
    """One read of every frame of a Bench2Drive clip: what the conversion fills in, and
    which frames cannot be used (with why)."""

    frames: int
    nan_compass: list[int] = field(default_factory=list)  # frames whose compass was NaN
    bad_frames: dict[int, str] = field(default_factory=dict)  # frame -> why it cannot be read
    static_vehicles: int = 0  # distinct parked vehicles (pose held)
    static_moved: int = 0  # sightings of a parked vehicle away from its held pose
    extra_ego_boxes: int = 0  # `ego_vehicle` boxes after element 0, dropped
    other_classes: dict[str, int] = field(default_factory=dict)  # box class -> boxes
    compass: dict[int, float] = field(default_factory=dict)  # the compass used on each NaN frame
    static_pose: dict[str, dict[str, list[float]]] = field(default_factory=dict)  # id -> held pose

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> ClipAudit:
        a = cls(**d)  # JSON keys are strings: the frame keys back to ints
        a.bad_frames = {int(k): v for k, v in a.bad_frames.items()}
        a.compass = {int(k): float(v) for k, v in a.compass.items()}
        return a


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def frame_problem(a: Any) -> str | None:
    """Why an annotation cannot be converted (None: it can)."""
    if not isinstance(a, dict):
        return f"annotation is a {type(a).__name__}, not a mapping"
    missing = [k for k in POSE_KEYS if k not in a]
    if missing:
        return f"annotation lacks {missing}"
    if not (_finite(a["x"]) and _finite(a["y"])):
        return f"non-finite ego position x={a['x']!r}, y={a['y']!r}"
    boxes = a["bounding_boxes"]
    if not isinstance(boxes, list) or not boxes or not isinstance(boxes[0], dict) or boxes[0].get("class") != EGO:
        first = boxes[0].get("class") if isinstance(boxes, list) and boxes and isinstance(boxes[0], dict) else None
        return f"bounding_boxes[0] is {first!r}, not the {EGO!r} (Bench2Drive lists the ego first)"
    if not all(isinstance(b, dict) for b in boxes):
        return "bounding_boxes holds an entry that is not a mapping"
    return None


def jpeg_problem(path: Path) -> str | None:
    """Why a JPEG cannot be used (None: it can), from its start and end markers only: a
    truncated file (an interrupted download) decodes to a partly grey image without any
    error, so the end marker is the check that catches it."""
    try:
        size = path.stat().st_size
        if size < 4:
            return f"{path.name}: {size} bytes"
        with open(path, "rb") as f:
            head = f.read(2)
            f.seek(max(0, size - 32))
            tail = f.read()
    except OSError as e:
        return f"{path.name}: {e.strerror or e}"
    if head != b"\xff\xd8":
        return f"{path.name}: not a JPEG (no start marker)"
    if b"\xff\xd9" not in tail:
        return f"{path.name}: truncated JPEG (no end marker)"
    return None


def _pose_of(b: dict[str, Any]) -> dict[str, list[float]]:
    return {k: [float(v) for v in b[k]] for k in ("location", "center", "rotation") if k in b}


def scan_clip(path: Path, frames: int, cameras: Sequence[str] = ()) -> ClipAudit:
    """Read every frame of the clip once: bad frames, NaN compasses and their fill, parked
    vehicles' held poses (see the module docstring)."""
    audit = ClipAudit(frames)
    raw_compass: list[float | None] = [None] * frames
    for f in range(frames):
        p = path / "anno" / f"{f:05d}.json.gz"
        if not p.is_file():
            audit.bad_frames[f] = f"anno/{p.name}: missing"
            continue
        try:
            a = read_anno(p)
        except ClipError as e:
            audit.bad_frames[f] = f"anno/{p.name}: unreadable ({e.__cause__ or e})"
            continue
        problem = frame_problem(a)
        if problem is not None:
            audit.bad_frames[f] = f"anno/{p.name}: {problem}"
            continue
        theta = a["theta"]
        raw_compass[f] = float(theta) if _finite(theta) else None
        for b in a["bounding_boxes"][1:]:
            cls = b.get("class")
            if cls == EGO:
                audit.extra_ego_boxes += 1
            elif cls not in CLASSES:
                audit.other_classes[str(cls)] = audit.other_classes.get(str(cls), 0) + 1
            elif cls == "vehicle" and b.get("state") == "static" and "location" in b:
                key = str(b.get("id"))
                held = audit.static_pose.setdefault(key, _pose_of(b))
                if math.dist(held["location"][:2], [float(v) for v in b["location"][:2]]) > STATIC_TOLERANCE_M:
                    audit.static_moved += 1
        image = next((f"camera/{cam}/{q}" for cam in cameras
                      if (q := jpeg_problem(path / "camera" / cam / f"{f:05d}.jpg"))), None)
        if image is not None:
            audit.bad_frames[f] = image
    audit.static_vehicles = len(audit.static_pose)
    valid = [c for c in raw_compass if c is not None]
    if not valid:
        raise ClipError(f"{path}: no frame has a finite compass `theta` ({len(audit.bad_frames)} bad frames): "
                        "the ego's heading is unknown")
    last = valid[0]  # before the first valid frame: the spawn heading
    for f, c in enumerate(raw_compass):
        if c is not None:
            last = c
        elif f not in audit.bad_frames:
            audit.nan_compass.append(f)
            audit.compass[f] = last
    return audit


def to_workbench(raw: dict[str, Any], compass: float, static_pose: dict[str, dict[str, list[float]]]) -> dict[str, Any]:
    """A raw Bench2Drive annotation in the workbench's conventions (module docstring):
    `theta` becomes the yaw of `compass` (the frame's own, or the fill of a NaN frame),
    the raw compass is kept as `compass`, extra ego boxes are dropped and parked vehicles
    stand still at their held pose. `raw` is not changed (it is cached and shared)."""
    a = dict(raw)
    a["compass"] = compass
    a["theta"] = compass_to_yaw(compass)
    boxes = raw["bounding_boxes"]
    out = [boxes[0]]
    for b in boxes[1:]:
        cls = b.get("class")
        if cls == EGO:
            continue
        if cls == "vehicle" and b.get("state") == "static":
            b = {**b, **static_pose.get(str(b.get("id")), {}), "speed": 0.0}
        out.append(b)
    a["bounding_boxes"] = out
    return a


@dataclass
class Bench2DriveClip(Clip):
    """A clip of a downloaded Bench2Drive set: `anno(frame)` is the converted record. The
    audit (one read of every frame) is made on first use, or handed over by `audit_clips`
    (cached there); `cameras` are the folders whose JPEGs it checks."""

    cameras: tuple[str, ...] = ()
    audit: ClipAudit | None = None

    def scanned(self) -> ClipAudit:
        if self.audit is None:
            self.audit = scan_clip(self.path, self.frames, self.cameras)
        return self.audit

    def anno(self, frame: int) -> dict[str, Any]:
        self._check(frame)
        audit = self.scanned()
        if frame in audit.bad_frames:
            raise ClipError(f"{self.path}: frame {frame:05d}: {audit.bad_frames[frame]}")
        raw = _cached_anno(str(self.path / "anno" / f"{frame:05d}.json.gz"))
        compass = audit.compass.get(frame, raw["theta"])
        return to_workbench(raw, float(compass), audit.static_pose)

    def image(self, camera: str, frame: int) -> np.ndarray:
        audit = self.scanned()
        if frame in audit.bad_frames:
            raise ClipError(f"{self.path}: frame {frame:05d}: {audit.bad_frames[frame]}")
        return super().image(camera, frame)


def open_bench2drive_clip(path: Path, cameras: tuple[str, ...] = ()) -> Bench2DriveClip:
    """A Bench2Drive clip folder: frames are numbered from 00000 to the last annotation; a
    frame missing in between is a bad frame of the audit, not a reason to drop the clip.
    Each camera folder must exist (a camera missing entirely is not a frame problem)."""
    anno = path / "anno"
    if not anno.is_dir():
        raise ClipError(f"{path}: no anno/ folder (not a Bench2Drive clip)")
    numbers = [int(m.group(1)) for p in anno.iterdir() if (m := FRAME.match(p.name))]
    if not numbers:
        raise ClipError(f"{path}: anno/ holds no %05d.json.gz frames")
    for cam in cameras:
        if not (path / "camera" / cam).is_dir():
            raise ClipError(f"{path / 'camera' / cam}: no such camera folder")
    return Bench2DriveClip(path, max(numbers) + 1, read_meta(path), cameras=tuple(cameras))


# -------------------------------------------------------------------------- a set's audit


@dataclass
class Bench2DriveReport:
    """What reading a Bench2Drive set filled in, left out and skipped (the run record's
    `data.bench2drive`)."""

    clips: int = 0
    frames: int = 0
    nan_compass: int = 0
    static_vehicles: int = 0
    static_moved: int = 0
    extra_ego_boxes: int = 0
    other_classes: dict[str, int] = field(default_factory=dict)
    bad_frames: list[tuple[str, int, str]] = field(default_factory=list)  # (clip, frame, why)
    samples_skipped: int = 0  # samples that needed a bad frame (data.skip_bad_frames=true)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["bad_frames"] = [list(b) for b in self.bad_frames]  # as JSON has them
        return d

    def format(self) -> str:
        other = f", other box classes {self.other_classes}" if self.other_classes else ""
        return (f"bench2drive: {self.clips} clips, {self.frames} frames; compass NaN on {self.nan_compass} frames "
                f"(previous valid heading used); {self.static_vehicles} parked vehicles held still "
                f"({self.static_moved} sightings had moved); {self.extra_ego_boxes} extra ego boxes dropped{other}; "
                f"{len(self.bad_frames)} bad frames, {self.samples_skipped} samples skipped")


def audit_clips(clips: Sequence[Clip], cache: Path | None = None
                ) -> tuple[list[Bench2DriveClip], list[tuple[Path, str]], Bench2DriveReport]:
    """Audit every Bench2Drive clip (one read of all its frames and the JPEG markers of
    its cameras); with `cache` (a folder) each clip's audit is kept in a JSON file keyed by
    its files' names, sizes and times, and read back by the next run. Returns the clips,
    those that cannot be used at all (e.g. no valid compass) with why, and the report."""
    report = Bench2DriveReport()
    kept, rejected = [], []
    for clip in clips:
        if not isinstance(clip, Bench2DriveClip):
            raise TypeError(f"{clip.path}: not opened as a Bench2Drive clip (data.format=bench2drive)")
        if clip.audit is None:
            try:
                clip.audit = _cached_audit(clip, cache)
            except ClipError as e:
                rejected.append((clip.path, str(e)))
                continue
        kept.append(clip)
        a = clip.audit
        report.clips += 1
        report.frames += a.frames
        report.nan_compass += len(a.nan_compass)
        report.static_vehicles += a.static_vehicles
        report.static_moved += a.static_moved
        report.extra_ego_boxes += a.extra_ego_boxes
        for k, n in a.other_classes.items():
            report.other_classes[k] = report.other_classes.get(k, 0) + n
        report.bad_frames += [(clip.name, f, why) for f, why in sorted(a.bad_frames.items())]
    return kept, rejected, report


def _cached_audit(clip: Bench2DriveClip, cache: Path | None) -> ClipAudit:
    if cache is None:
        return scan_clip(clip.path, clip.frames, clip.cameras)
    folders = ("anno", *(f"camera/{c}" for c in clip.cameras))
    key = stable_hash({"files": clip_fingerprint(clip.path, folders), "frames": clip.frames,
                       "cameras": list(clip.cameras), "static_tolerance_m": STATIC_TOLERANCE_M, "format": 1})
    path = Path(cache) / f"{clip.name}-{key}.json"
    if path.is_file():
        try:
            return ClipAudit.from_json(json.loads(path.read_text()))
        except (ValueError, TypeError) as e:
            log.warning("%s: unreadable audit cache (%r): reading the clip again", path, e)
    audit = scan_clip(clip.path, clip.frames, clip.cameras)
    write_text_atomic(path, json.dumps(audit.to_json()))
    return audit


def needed_frames(t: int, pad_history: bool) -> list[int]:
    """Every frame a sample at t reads: its history, itself, its future waypoints (the
    world targets' frames are among them)."""
    return [*history_frames(t, WAYPOINTS, pad_history), t, *(t + STEP * k for k in range(1, WAYPOINTS + 1))]


def usable_frames(pad_history: bool) -> Callable[[Clip, int], bool]:
    """A `select_keys` filter: false for a sample that needs a bad frame of its clip."""
    def keep(clip: Clip, t: int) -> bool:
        bad = clip.audit.bad_frames if isinstance(clip, Bench2DriveClip) and clip.audit else {}
        return not bad or not any(f in bad for f in needed_frames(t, pad_history))
    return keep


def bad_frames_error(bad: Iterable[tuple[str, int, str]], root: Path) -> ClipError:
    """The error for bad frames without data.skip_bad_frames, naming each clip and frame."""
    bad = list(bad)
    lines = [f"  {clip}: frame {f:05d}: {why}" for clip, f, why in bad[:20]]
    more = f"\n  ... and {len(bad) - 20} more" if len(bad) > 20 else ""
    return ClipError(f"{root}: {len(bad)} bad frames (missing or corrupt annotation or image):\n"
                     + "\n".join(lines) + more
                     + "\nset data.skip_bad_frames=true to skip (and count) the samples that need them")
