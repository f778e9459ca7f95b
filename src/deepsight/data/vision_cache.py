"""A disk cache of the frozen vision tower's outputs, so training never runs the tower.

The paper freezes the vision encoder; its image embeddings are then a pure function of the
image, and a training run can read them instead of recomputing them every step (on 2 CPU
cores the tower is about 40% of a tiny training step). One file per clip holds the
embeddings of every (camera, frame) the indexed samples use; the key covers the tower's
weights, the image size and normalisation, so a different tower never reads stale files.
"""

from __future__ import annotations

import hashlib
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import torch
from tqdm import tqdm

from deepsight.cache import NotPreparedError, TensorStore, clip_fingerprint, hash_weights
from deepsight.conventions import history_frames
from deepsight.data.clips import Clip
from deepsight.data.samples import SampleKey

log = logging.getLogger(__name__)


def clip_version(clip: Clip) -> str:
    """12 hex digits of what a clip's cached features depend on: its folder's files, or for
    a source without a clip folder of its own (a nuScenes scene: its records in the shared
    tables) the source's own fingerprint, so changed data is never served stale features."""
    own = getattr(clip, "fingerprint", None)
    return (own() if callable(own) else clip_fingerprint(clip.path))[:12]


class VisionModel(Protocol):
    """What the cache uses of a model (`deepsight.model.DeepSightModel` is one); typed
    here so that the data layer never imports the model."""

    cfg: Any  # .model: freeze_vision, history_frames, backbone, image_height, image_width
    vision_tower: torch.nn.Module
    training: bool

    def make_processor(self) -> Any: ...

    def encode_images(self, pixel_values: torch.Tensor, image_grid_thw: torch.Tensor) -> torch.Tensor: ...

    def eval(self) -> Any: ...

    def train(self, mode: bool = True) -> Any: ...


@dataclass
class VisionCacheStats:
    clips: int = 0
    clips_computed: int = 0
    images_encoded: int = 0
    seconds: float = 0.0

    def __str__(self) -> str:
        return (f"vision features: {self.clips} clips, computed {self.clips_computed} "
                f"({self.images_encoded} images) in {self.seconds:.1f} s")


class VisionFeatureCache:
    """`prepare(clips, keys)` encodes what is missing; `get(clip, frame)` returns a sample's
    `image_embeds` [(V + history) * tokens, hidden] in the processor's image order (cameras
    at t, then the history camera at t-0.5 s, t-1.0 s, ...)."""

    def __init__(self, model: VisionModel, cameras: Sequence[str], history_camera: str,
                 cache_dir: Path, batch_images: int = 64, pad_history: bool = False):
        if not model.cfg.model.freeze_vision:
            raise ValueError("a vision-feature cache needs model.freeze_vision=true (a trained tower changes)")
        self.model, self.cameras, self.history_camera = model, list(cameras), history_camera
        self.history = model.cfg.model.history_frames
        self.pad_history = pad_history
        self.processor = model.make_processor()
        self.batch_images = batch_images
        m = model.cfg.model
        self.store = TensorStore(Path(cache_dir), {
            "kind": "vision-features", "tower": hash_weights(model.vision_tower), "backbone": m.backbone,
            "image": [m.image_height, m.image_width], "normalise": "clip-mean-std",
        }, prefix="vision")
        self._loaded: dict[str, tuple[dict[tuple[str, int], int], torch.Tensor]] = {}

    def _needed(self, frames: Sequence[int]) -> list[tuple[str, int]]:
        need = {(cam, t) for t in frames for cam in self.cameras}
        need |= {(self.history_camera, f) for t in frames for f in history_frames(t, self.history, self.pad_history)}
        return sorted(need, key=lambda x: (x[1], x[0]))

    def prepare(self, clips: Sequence[Clip], keys: Sequence[SampleKey], progress: bool = True,
                require: bool = False) -> VisionCacheStats:
        t0, stats = time.perf_counter(), VisionCacheStats(clips=len({k.clip for k in keys}))
        by_clip: dict[int, list[int]] = {}
        for k in keys:
            by_clip.setdefault(k.clip, []).append(k.frame)
        todo = []
        for ci, frames in by_clip.items():
            clip, need = clips[ci], self._needed(frames)
            cached = self._load(clip)
            have = set() if cached is None else set(self._pairs(cached))
            missing = [x for x in need if x not in have]
            if missing:
                todo.append((clip, missing, cached))
            else:
                self._remember(clip, cached)
        if todo and require:
            clip, missing, _ = todo[0]
            raise NotPreparedError(f"vision features: {len(todo)} clips lack cached frames, first {clip.path} "
                                   f"({len(missing)} images) in {self.store.dir}")
        was_training = self.model.training
        self.model.eval()
        try:
            for clip, missing, cached in tqdm(todo, desc="vision features", unit="clip",
                                              disable=not progress or not todo):
                embeds = []
                for i in range(0, len(missing), self.batch_images):
                    part = missing[i:i + self.batch_images]
                    imgs = torch.stack([torch.as_tensor(clip.image(cam, f)) for cam, f in part]).numpy()
                    pix, grid = self.processor.image_patches(imgs)
                    with torch.no_grad():
                        e = self.model.encode_images(pix.to(self._device()), grid.to(self._device()))
                    embeds.append(e.reshape(len(part), -1, e.shape[-1]).to(torch.float16).cpu())
                tensors = {"cams": torch.tensor([self._cam_index(c) for c, _ in missing]),
                           "frames": torch.tensor([f for _, f in missing]), "embeds": torch.cat(embeds)}
                if cached is not None:  # keep what an earlier prepare encoded: the entry only grows
                    tensors = {k: torch.cat([cached[k], tensors[k]]) for k in tensors}
                self.store.save(clip.name, self._fingerprint(clip, self._pairs(tensors)), tensors)
                self._remember(clip, tensors)
                stats.clips_computed += 1
                stats.images_encoded += len(missing)
        finally:
            self.model.train(was_training)
        stats.seconds = time.perf_counter() - t0
        log.info("%s", stats)
        return stats

    def get(self, clip: Clip, frame: int) -> torch.Tensor:
        if clip.name not in self._loaded:
            raise KeyError(f"{clip.path}: vision features not prepared (call prepare first)")
        index, embeds = self._loaded[clip.name]
        order = [(cam, frame) for cam in self.cameras]
        order += [(self.history_camera, f) for f in history_frames(frame, self.history, self.pad_history)]
        try:
            rows = [index[o] for o in order]
        except KeyError as e:
            raise KeyError(f"{clip.path}: no cached vision features for {e.args[0]}") from e
        return embeds[rows].reshape(-1, embeds.shape[-1]).float()

    # -- bookkeeping ------------------------------------------------------------------
    def _cam_index(self, cam: str) -> int:
        names = self._camera_names()
        return names.index(cam)

    def _camera_names(self) -> list[str]:
        return list(dict.fromkeys([*self.cameras, self.history_camera]))

    def _remember(self, clip: Clip, tensors: dict[str, torch.Tensor]) -> None:
        names = self._camera_names()
        index = {(names[int(c)], int(f)): i for i, (c, f) in enumerate(zip(tensors["cams"], tensors["frames"], strict=True))}
        self._loaded[clip.name] = (index, tensors["embeds"])

    def _pairs(self, tensors: dict[str, torch.Tensor]) -> list[tuple[str, int]]:
        names = self._camera_names()
        return [(names[int(c)], int(f)) for c, f in zip(tensors["cams"], tensors["frames"], strict=True)]

    def _fingerprint(self, clip: Clip, held: list[tuple[str, int]]) -> str:
        """This clip version (its files) + the camera order + the (camera, frame) pairs held."""
        cams = hashlib.sha1(repr(self._camera_names()).encode()).hexdigest()[:6]
        held_h = hashlib.sha1(repr(sorted(held, key=lambda x: (x[1], x[0]))).encode()).hexdigest()[:6]
        return f"{clip_version(clip)}{cams}{held_h}"

    def _load(self, clip: Clip) -> dict[str, torch.Tensor] | None:
        """The clip's cached entry for this version of its files and this camera order,
        whichever frames it holds (None: nothing cached). An entry is used only when its
        name is the fingerprint of what it holds; entries written before entries could grow
        (fingerprint: the camera order and the frames asked for then) are read too."""
        version = clip_version(clip)
        for p in sorted(self.store.dir.glob(f"{clip.name}-{version}*.pt")):
            fp = p.name[len(clip.name) + 1:-3]
            data = self.store.load(clip.name, fp)
            if data is None:
                continue
            try:
                held = self._pairs(data)
            except IndexError:  # written with more cameras than this order names: another entry
                continue
            legacy = hashlib.sha1(repr((self._camera_names(), held)).encode()).hexdigest()[:12]
            if fp == self._fingerprint(clip, held) or fp == version + legacy:
                return data
        return None

    def _device(self) -> torch.device:
        return next(self.model.vision_tower.parameters()).device
