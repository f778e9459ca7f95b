"""Which images make a sample's world target, and how BEV frames are warped into the ego frame.

For a sample at frame t the targets are the frames t + offsets (offsets 0 or 0, 5, 10, 15,
20 at 10 Hz: t+0 .. t+2.0 s; a source at another rate steps by its own frames per 0.5 s,
`meta["hz"]`: nuScenes keyframes, 2 Hz, 0 .. 4). BEV frames are ego-centred, so the scene at t+k is drawn around
the ego *at t+k*; DeepSight predicts it in the ego frame *at t*, so each future BEV frame is
warped by the rigid motion between the two ego poses (one cv2.warpAffine). Front-camera
targets are perspective images and are used as they are.

BEV pixel convention (docs/data_format.md): ego x (forward) up, ego y (right) to the right;
`ego_pixel` [row, col] is the pixel whose centre is the ego; so an ego-frame point (x, y)
in metres lies at col = ego_col + y / mpp, row = ego_row - x / mpp.

`source=annotations` draws each target frame from its annotation boxes as a BEV class map
(deepsight.targets.anno_bev), directly in the ego frame at t, for clips without usable
top-down images (a downloaded Bench2Drive set).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from deepsight.conventions import BEV_CLASSES, BEV_COLORS
from deepsight.data.clips import FORMATS, Clip, ClipError, open_clip
from deepsight.data.samples import source_step
from deepsight.targets.anno_bev import render_annotation_bev
from deepsight.targets.base import ConfigError

STEP = 5  # frames between target frames: 0.5 s at 10 Hz
VIEWS = ("bev", "front")
SOURCES = ("rgb_top_down", "bev_semantic", "annotations")
ANNOTATIONS = "annotations"  # drawn from the boxes: no camera folder
FRONT_CAMERA = "rgb_front"
# the grid of annotation-drawn BEVs without meta.json `bev` or world.bev: the embedded BEV's
ANNOTATION_BEV = {"size": 128, "meters_per_pixel": 0.5}

# bev_semantic class id -> RGB: the embedded world's own fixed top-down colours, so cached
# targets never change with the weather and a colourised class map looks like rgb_top_down.
PALETTE = np.array([BEV_COLORS[i] for i in range(len(BEV_CLASSES))], dtype=np.uint8)  # [14, 3]


class ViewError(ClipError):
    """A target frame or BEV geometry that does not exist; names the clip and frame."""


@dataclass(frozen=True)
class BevOverride:
    """BEV scale for clips without meta.json (a downloaded Bench2Drive set)."""

    meters_per_pixel: float | None = None
    ego_pixel: tuple[float, float] | None = None  # [row, col]; None: (H // 2, W // 2)


@dataclass(frozen=True)
class ViewConfig:
    """Mirrors the view keys of conf/world/*.yaml (`theta_offset` comes from conf/data)."""

    frames: int = 5  # 1..5 target frames, 0.5 s apart from `start`
    start: float = 0.0  # s after t of the first target frame (one-frame rows: 0.5, a future frame as FSDrive)
    view: str = "bev"  # bev | front
    source: str = "rgb_top_down"  # bev only: rgb_top_down | bev_semantic (colourised)
    bev: BevOverride = field(default_factory=BevOverride)
    fill: tuple[int, int, int] = (0, 0, 0)  # RGB of warped pixels that have no source
    theta_offset: float = 0.0  # yaw = theta + offset (data.theta_offset)
    clip_format: str = "embedded"  # data.format: how clips opened from a path are read

    def __post_init__(self) -> None:
        if not 1 <= int(self.frames) <= 5:
            raise ConfigError(f"world.frames={self.frames}: must be 1..5 (paper: 1 or 5)")
        k = float(self.start) / 0.5
        if k != round(k) or k < 0 or round(k) + int(self.frames) > 5:
            raise ConfigError(f"world.start={self.start}: must be a multiple of 0.5 s with the last of the "
                              f"{self.frames} frame(s) at most 2.0 s after t (the samples' future window)")
        if self.view not in VIEWS:
            raise ConfigError(f"world.view={self.view!r}: must be one of {VIEWS}")
        if self.view == "bev" and self.source not in SOURCES:
            raise ConfigError(f"world.source={self.source!r}: must be one of {SOURCES}")
        if len(self.fill) != 3 or not all(0 <= int(c) <= 255 for c in self.fill):
            raise ConfigError(f"world.fill={self.fill!r}: must be three 0..255 RGB values")
        if self.clip_format not in FORMATS:
            raise ConfigError(f"data.format={self.clip_format!r}: must be one of {FORMATS}")

    @property
    def offsets(self) -> tuple[int, ...]:
        """Frames after t of each target frame at 10 Hz: start, start + 0.5 s, ... (the
        cache keys' form; `frame_offsets` gives them for a clip at its own rate)."""
        return self.frame_offsets(STEP)

    def frame_offsets(self, step: int) -> tuple[int, ...]:
        """The same, for a source with `step` frames per 0.5 s."""
        first = round(float(self.start) / 0.5)
        return tuple(step * (first + k) for k in range(int(self.frames)))

    @property
    def camera(self) -> str:
        """The folder under camera/ that the targets are read from (`annotations`: none)."""
        return self.source if self.view == "bev" else FRONT_CAMERA

    @property
    def folders(self) -> tuple[str, ...]:
        """The camera folders a clip needs for these targets."""
        return () if self.camera == ANNOTATIONS else (self.camera,)

    def image_settings(self) -> dict[str, Any]:
        """What defines one frame's image before any warp: the camera folder (and the palette
        that colourises a class map)."""
        s: dict[str, Any] = {"camera": self.camera}
        if self.camera in ("bev_semantic", ANNOTATIONS):
            s["palette"] = PALETTE.tolist()
        if self.camera == ANNOTATIONS:
            s["grid"] = [ANNOTATION_BEV, self.bev.meters_per_pixel, self.bev.ego_pixel]  # and meta.json's `bev`
        if self.clip_format != "embedded":  # other poses and boxes (embedded keys stay as they were)
            s["clip_format"] = self.clip_format
        return s

    def settings(self) -> dict[str, Any]:
        """Everything that changes the target images (for cache keys)."""
        s: dict[str, Any] = {"view": self.view, "offsets": list(self.offsets), **self.image_settings()}
        if self.view == "bev":
            s.update(fill=list(self.fill), theta_offset=float(self.theta_offset),
                     bev_override=[self.bev.meters_per_pixel, self.bev.ego_pixel],
                     interpolation=self.interpolation_name)
        return s

    @property
    def interpolation_name(self) -> str:
        # class maps must stay crisp: nearest; RGB renders: bilinear
        return "linear" if self.source == "rgb_top_down" else "nearest"


@dataclass(frozen=True)
class BevGeometry:
    """Pixel grid of one clip's BEV images."""

    meters_per_pixel: float
    ego_row: float
    ego_col: float
    size: tuple[int, int]  # H, W

    def ego_to_pixel(self) -> np.ndarray:
        """3x3: ego (x fwd, y right, 1) metres -> (col, row, 1) pixels (cv2 order)."""
        k = 1.0 / self.meters_per_pixel
        return np.array([[0.0, k, self.ego_col], [-k, 0.0, self.ego_row], [0.0, 0.0, 1.0]])


def ego_to_world(x: float, y: float, yaw: float) -> np.ndarray:
    """3x3: ego-frame metres -> world metres for the ego pose (x, y, yaw)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def warp_matrix(pose_src: tuple[float, float, float], pose_dst: tuple[float, float, float],
                geom: BevGeometry) -> np.ndarray:
    """2x3 map from dst pixels (BEV around pose_dst) to src pixels (BEV around pose_src):
    dst pixel -> dst ego -> world -> src ego -> src pixel. Use with cv2.WARP_INVERSE_MAP."""
    a = geom.ego_to_pixel()
    m = a @ np.linalg.inv(ego_to_world(*pose_src)) @ ego_to_world(*pose_dst) @ np.linalg.inv(a)
    return m[:2]


def warp_bev(image: np.ndarray, pose_src: tuple[float, float, float], pose_dst: tuple[float, float, float],
             geom: BevGeometry, fill: tuple[int, int, int], nearest: bool = False) -> np.ndarray:
    """The BEV image drawn around pose_src, redrawn around pose_dst (same size) [H, W, 3]."""
    h, w = image.shape[:2]
    flags = (cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR) | cv2.WARP_INVERSE_MAP
    return cv2.warpAffine(image, warp_matrix(pose_src, pose_dst, geom), (w, h), flags=flags,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=tuple(int(c) for c in fill))


def colourise(ids: np.ndarray, where: str) -> np.ndarray:
    """bev_semantic class ids [H, W] -> RGB [H, W, 3] by the fixed palette."""
    if ids.ndim != 2:
        raise ViewError(f"{where}: bev_semantic must be a single-channel class map, got shape {ids.shape}")
    bad = np.unique(ids[ids >= len(PALETTE)])
    if bad.size:
        raise ViewError(f"{where}: class ids {bad.tolist()} are not bev_semantic classes (0..{len(PALETTE) - 1})")
    return PALETTE[ids]


def as_clip(clip: Clip | Path | str, view: ViewConfig) -> Clip:
    """A Clip (the data module's reader); a path is opened as `view.clip_format` and
    checked for the images of `view.folders`."""
    return clip if isinstance(clip, Clip) else open_clip(Path(clip), view.folders, view.clip_format)


class TargetViews:
    """The target images of (clip, t): [F, H, W, 3] uint8 RGB, warped into the ego frame at t."""

    def __init__(self, cfg: ViewConfig):
        self.cfg = cfg
        self._geom: dict[str, BevGeometry] = {}

    def check(self, clip: Clip, t: int) -> None:
        """Raise ViewError naming clip and frame when a target frame does not exist."""
        offsets = self.offsets(clip)
        last = t + offsets[-1]
        if t < 0 or last >= clip.frames:
            raise ViewError(
                f"{clip.path}: no world target at frame {t}: it needs frames {t}..{last} "
                f"(t + {0.5 * offsets[-1] / source_step(clip):.1f} s) but the clip has frames "
                f"0..{clip.frames - 1}")

    def offsets(self, clip: Clip) -> tuple[int, ...]:
        """The target frames' offsets after t in `clip`'s own frames."""
        return self.cfg.frame_offsets(source_step(clip))

    def pairs(self, clip: Clip, t: int) -> list[tuple[int, int]]:
        """(source frame, reference frame) per target frame; reference -1 means unwarped
        (front view, and the current BEV frame, which is already in the ego frame at t)."""
        self.check(clip, t)
        if self.cfg.view == "front":
            return [(t + k, -1) for k in self.offsets(clip)]
        return [(t + k, t if k else -1) for k in self.offsets(clip)]

    def load(self, clip: Clip, t: int) -> np.ndarray:
        return np.stack([self.image(clip, src, ref) for src, ref in self.pairs(clip, t)])

    def image(self, clip: Clip, src: int, ref: int) -> np.ndarray:
        """Frame `src` as RGB uint8 [H, W, 3], warped into the ego frame at `ref` (-1: as is)."""
        if self.cfg.camera == ANNOTATIONS:
            return PALETTE[self.annotation_ids(clip, src, src if ref < 0 else ref)]
        img = clip.image(self.cfg.camera, src)
        if self.cfg.camera == "bev_semantic":
            img = colourise(img, str(clip.image_path(self.cfg.camera, src)))
        if ref < 0 or ref == src:
            return img
        geom = self.geometry(clip, img.shape[:2])
        return warp_bev(img, self.pose(clip, src), self.pose(clip, ref), geom, self.cfg.fill,
                        nearest=self.cfg.interpolation_name == "nearest")

    def pose(self, clip: Clip, frame: int) -> tuple[float, float, float]:
        a = clip.anno(frame)
        try:
            return float(a["x"]), float(a["y"]), float(a["theta"]) + float(self.cfg.theta_offset)
        except KeyError as e:
            raise ViewError(f"{clip.path}/anno/{frame:05d}.json.gz: missing key {e} (ego pose)") from e

    def annotation_ids(self, clip: Clip, src: int, ref: int) -> np.ndarray:
        """Frame `src`'s boxes as BEV class ids [H, W], seen from the ego at frame `ref`."""
        g = self.annotation_geometry(clip)
        try:
            return render_annotation_bev(clip.anno(src), self.pose(clip, ref), g.size, g.meters_per_pixel,
                                         (g.ego_row, g.ego_col))
        except (KeyError, IndexError, TypeError, ValueError) as e:
            raise ViewError(f"{clip.path}/anno/{src:05d}.json.gz: a box lacks {e} (the annotation BEV needs each "
                            "box's location or center, rotation and extent)") from e

    def annotation_geometry(self, clip: Clip) -> BevGeometry:
        """The grid of annotation-drawn BEVs: meta.json `bev` (the clip's own BEV grid), else
        world.bev.meters_per_pixel / ego_pixel on `ANNOTATION_BEV`'s size, else that grid."""
        size = int(ANNOTATION_BEV["size"])
        if clip.meta.get("bev") or self.cfg.bev.meters_per_pixel is not None:
            return bev_geometry(clip, (size, size), self.cfg.bev)
        return BevGeometry(float(ANNOTATION_BEV["meters_per_pixel"]), size // 2, size // 2, (size, size))

    def geometry(self, clip: Clip, shape: tuple[int, int]) -> BevGeometry:
        """The clip's BEV grid: meta.json `bev`, else the world.bev override, else an error."""
        key = str(clip.path)
        if key not in self._geom:
            self._geom[key] = bev_geometry(clip, shape, self.cfg.bev)
        g = self._geom[key]
        if g.size != tuple(shape):
            raise ViewError(f"{clip.path}: BEV image is {shape[0]}x{shape[1]} px but its BEV geometry "
                            f"says {g.size[0]}x{g.size[1]}")
        return g


def bev_geometry(clip: Clip, shape: tuple[int, int], override: BevOverride) -> BevGeometry:
    h, w = int(shape[0]), int(shape[1])
    bev = clip.meta.get("bev")
    if bev:
        try:
            size = bev["size"]
            size = (int(size), int(size)) if np.isscalar(size) else (int(size[0]), int(size[1]))
            row, col = bev["ego_pixel"]
            return BevGeometry(float(bev["meters_per_pixel"]), float(row), float(col), size)
        except (KeyError, TypeError, ValueError) as e:
            raise ViewError(f"{clip.path / 'meta.json'}: malformed 'bev' entry {bev!r} "
                            f"(needs size, meters_per_pixel, ego_pixel): {e}") from e
    if override.meters_per_pixel is None:
        raise ViewError(
            f"{clip.path}: no BEV scale: meta.json has no 'bev' entry and world.bev.meters_per_pixel "
            f"is not set (set world.bev.meters_per_pixel, and world.bev.ego_pixel if the ego is not at the image centre, for Bench2Drive clips)")
    row, col = override.ego_pixel if override.ego_pixel is not None else (h // 2, w // 2)
    return BevGeometry(float(override.meters_per_pixel), float(row), float(col), (h, w))
