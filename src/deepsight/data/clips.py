"""Read clips in the Bench2Drive layout (embedded world or a downloaded Bench2Drive set).

One reader for both: the embedded world writes Bench2Drive's own layout
(docs/data_format.md). `fmt` says whose annotations they are: "embedded" clips are in the
workbench's conventions already; "bench2drive" clips (a downloaded set) are converted
once, by deepsight.data.bench2drive. A folder that is not a complete clip is never
silently ignored: `find_clips` returns it among `rejected` with the reason, and callers
report the count.
"""

from __future__ import annotations

import gzip
import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from deepsight.cache import clip_fingerprint, stable_hash

CAMERAS = ("front", "front_left", "front_right", "back", "back_left", "back_right")
FORMATS = ("embedded", "bench2drive", "nuscenes")  # data.format: whose conventions the annotations are in


class ClipError(ValueError):
    """A clip that cannot be read; the message names the clip and the file."""


def read_anno(path: str | Path) -> dict[str, Any]:
    """One `anno/%05d.json.gz` record (the one annotation reader: clips, tests, tools)."""
    try:
        with gzip.open(path, "rt", encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError, EOFError) as e:
        raise ClipError(f"{path}: unreadable annotation ({e})") from e


_cached_anno = lru_cache(maxsize=4096)(read_anno)  # a clip's frames are read many times per epoch


@dataclass
class Clip:
    """One clip folder: its frames, annotations and images."""

    path: Path
    frames: int
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.path.name

    def anno(self, frame: int) -> dict[str, Any]:
        self._check(frame)
        return _cached_anno(str(self.path / "anno" / f"{frame:05d}.json.gz"))

    def image_path(self, camera: str, frame: int) -> Path:
        """`camera` is a folder name under camera/: rgb_front, rgb_top_down, bev_semantic, ..."""
        self._check(frame)
        ext = ".png" if camera == "bev_semantic" else ".jpg"
        return self.path / "camera" / camera / f"{frame:05d}{ext}"

    def image(self, camera: str, frame: int) -> np.ndarray:
        """RGB uint8 [H, W, 3] (or [H, W] class ids for bev_semantic)."""
        p = self.image_path(camera, frame)
        flag = cv2.IMREAD_UNCHANGED if camera == "bev_semantic" else cv2.IMREAD_COLOR
        img = cv2.imread(str(p), flag)
        if img is None:
            raise ClipError(f"{p}: missing or unreadable image")
        return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)

    def _check(self, frame: int) -> None:
        if not 0 <= frame < self.frames:
            raise ClipError(f"{self.path}: frame {frame} out of range (clip has {self.frames} frames)")


@dataclass
class ClipScan:
    clips: list[Clip]
    rejected: list[tuple[Path, str]]  # (folder, reason): reported, never silently dropped


def open_clip(path: Path, cameras: tuple[str, ...] = (), fmt: str = "embedded") -> Clip:
    """Open one clip, checking that annotations are numbered without gaps and that each
    requested camera folder has one image per frame. With fmt="bench2drive" a
    `Bench2DriveClip` (converted annotations; a missing frame is a bad frame of its audit)."""
    path = Path(path)
    if fmt == "bench2drive":
        from deepsight.data.bench2drive import open_bench2drive_clip  # it imports this module

        return open_bench2drive_clip(path, tuple(cameras))
    if fmt == "nuscenes":
        raise ClipError(f"{path}: nuScenes scenes are read from their version's tables (find_clips(<root>/<version>, "
                        "fmt='nuscenes')), not as clip folders")
    if fmt != "embedded":
        raise ValueError(f"data.format={fmt!r}: must be one of {FORMATS}")
    anno = path / "anno"
    if not anno.is_dir():
        raise ClipError(f"{path}: no anno/ folder (not a Bench2Drive clip)")
    names = sorted(p.name for p in anno.glob("*.json.gz"))
    if not names:
        raise ClipError(f"{path}: anno/ holds no *.json.gz frames")
    expected = [f"{i:05d}.json.gz" for i in range(len(names))]
    if names != expected:
        gap = next(e for n, e in zip(names, expected, strict=False) if n != e)
        raise ClipError(f"{path}: annotation frames are not numbered without gaps (first missing: {gap})")
    for cam in cameras:
        d = path / "camera" / cam
        n = len(list(d.glob("*.png" if cam == "bev_semantic" else "*.jpg"))) if d.is_dir() else 0
        if n != len(names):
            raise ClipError(f"{d}: {n} images for {len(names)} annotation frames")
    return Clip(path, len(names), read_meta(path))


def read_meta(path: Path) -> dict[str, Any]:
    """A clip's optional meta.json (the embedded world's extras; {} when absent)."""
    if not (path / "meta.json").is_file():
        return {}
    try:
        return json.loads((path / "meta.json").read_text())
    except ValueError as e:
        raise ClipError(f"{path / 'meta.json'}: malformed JSON ({e})") from e


def find_clips(root: Path, cameras: tuple[str, ...] = (), fmt: str = "embedded") -> ClipScan:
    """Every clip folder directly under `root` (opened as `fmt`, see `open_clip`). Folders
    being written (names starting with '.' or ending in '.tmp') and broken clips are
    returned in `rejected`."""
    root = Path(root)
    if fmt == "nuscenes":  # `root` is a nuScenes version's tables folder: its scenes are the clips
        from deepsight.data.nuscenes import find_scenes  # it imports this module

        return find_scenes(root, cameras)
    if not root.is_dir():
        raise ClipError(f"{root}: no such clips folder")
    clips, rejected = [], []
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        if d.name.startswith(".") or d.name.endswith(".tmp"):
            rejected.append((d, "incomplete (being written or interrupted)"))
            continue
        try:
            clips.append(open_clip(d, cameras, fmt))
        except ClipError as e:
            rejected.append((d, str(e)))
    return ClipScan(clips, rejected)


def read_clip_list(path: str | Path) -> list[str]:
    """The clip names of a split file (`data.split_file`): one name a line (blank lines and
    '#' comments skipped), or a JSON list of names, or a JSON object of such lists
    (Bench2Drive's bench2drive_base_train_val_split.json: all its lists, since the
    workbench makes its own validation split). A name may carry folders ("v1/<clip>"):
    its last part is the clip folder's name."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ClipError(f"data.split_file={path}: cannot read it ({e.strerror or e})") from e
    if path.suffix == ".json":
        try:
            data = json.loads(text)
        except ValueError as e:
            raise ClipError(f"data.split_file={path}: malformed JSON ({e})") from e
        lists = list(data.values()) if isinstance(data, dict) else [data]
        if not all(isinstance(v, list) and all(isinstance(n, str) for n in v) for v in lists):
            raise ClipError(f"data.split_file={path}: expected a list of clip names or an object of such lists")
        names = [n for v in lists for n in v]
    else:
        names = [line.split("#", 1)[0].strip() for line in text.splitlines()]
    names = list(dict.fromkeys(Path(n).name for n in names if n.strip()))  # in order, once each
    if not names:
        raise ClipError(f"data.split_file={path}: lists no clip")
    return names


@dataclass
class SplitSelection:
    """What a split file chose from a clips folder (the run record's `data.split`)."""

    split_file: str
    listed: int
    missing: list[str]  # listed, but no folder of that name under data.clips
    unlisted: int  # folders under data.clips the list leaves out


def select_listed(scan: ClipScan, split_file: str | Path) -> tuple[ClipScan, SplitSelection]:
    """The clips (and rejected folders) of `scan` that the split file lists, and which
    listed names have no folder. The caller decides whether missing ones are an error."""
    names = read_clip_list(split_file)
    wanted = set(names)
    present = {c.name for c in scan.clips} | {Path(p).name for p, _ in scan.rejected}
    kept = ClipScan([c for c in scan.clips if c.name in wanted],
                    [(p, r) for p, r in scan.rejected if Path(p).name in wanted])
    unlisted = len(scan.clips) + len(scan.rejected) - len(kept.clips) - len(kept.rejected)
    return kept, SplitSelection(str(split_file), len(names), [n for n in names if n not in present], unlisted)


def folder_fingerprint(root: Path, fmt: str = "embedded", split_file: str | Path | None = None) -> str | None:
    """The fingerprint of the clips `root` holds now (None: no folder or no clip yet);
    with `split_file`, of those it lists."""
    root = Path(root)
    scan = find_clips(root, fmt=fmt) if root.is_dir() else ClipScan([], [])
    if split_file and scan.clips:
        scan = select_listed(scan, split_file)[0]
    return clips_fingerprint(scan.clips) if scan.clips else None


def clip_source(data: Any) -> tuple[str, str, str | None]:
    """Where the clips of a `data` config (node or mapping) come from: its folder, format
    and split file, the arguments of `folder_fingerprint` (callers cache by them)."""
    split = data.get("split_file")
    return str(data["clips"]), str(data.get("format") or "embedded"), None if split is None else str(split)


def clips_fingerprint(clips: list[Clip]) -> str:
    """12 hex digits of a clip set: each clip's name and annotation files (not their
    modification times: copied data keeps it). A run records it; more or other clips
    make another run. A nuScenes scene gives its own (`NuScenesScene.fingerprint`)."""
    return stable_hash(sorted((c.name, c.fingerprint() if hasattr(c, "fingerprint") else
                               clip_fingerprint(c.path, ("anno",), mtimes=False)) for c in clips), 12)
