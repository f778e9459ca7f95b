"""The world-target cache: frozen target-encoder outputs per clip, computed once.

`WorldTargets(encoder, view_cfg, cache_dir)`; `prepare(index)` computes what is missing
(one file per clip: [n_samples, F, T, D] fp16 features or [n_samples, F, T] int16 codes,
plus the frame list), `get(clip, frame)` only reads. Training never runs the encoder. The
generic parts (keys, fingerprints, atomic tensor files) are deepsight.cache's.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from deepsight.cache import CacheError, NotPreparedError, TensorStore, clip_fingerprint, stable_hash  # noqa: F401 (re-exported)
from deepsight.data.clips import Clip
from deepsight.targets.base import TargetEncoder
from deepsight.targets.views import TargetViews, ViewConfig, as_clip

log = logging.getLogger(__name__)


@dataclass
class PrepareStats:
    """What one `prepare` call did (the training script logs it)."""

    clips: int = 0
    clips_computed: int = 0
    samples: int = 0
    samples_computed: int = 0
    images_encoded: int = 0
    seconds: float = 0.0

    def __str__(self) -> str:
        return (f"world targets: {self.samples} samples in {self.clips} clips; computed "
                f"{self.samples_computed} samples ({self.images_encoded} images) in "
                f"{self.clips_computed} clips, {self.seconds:.1f} s")


def dataset_tag(clip_dir: Path) -> str:
    """The folder of clips a clip belongs to: its name plus a digest of its absolute path."""
    parent = Path(clip_dir).resolve().parent
    return f"{parent.name}-{stable_hash(str(parent), 8)}"


class WorldTargets:
    """Cached world targets of an index of (clip, frame) samples.

    The key of the cache folder covers the encoder fingerprint (weights + config) and the
    view settings (view, source, frame offsets, warp fill, theta offset, BEV override); each
    clip's file is named by the clip's fingerprint and lives under its dataset's folder, so a
    changed or added clip recomputes only itself.
    """

    def __init__(self, encoder: TargetEncoder, view: ViewConfig, cache_dir: Path | str,
                 encode_batch: int = 64):
        self.encoder = encoder
        self.view = view
        self.views = TargetViews(view)
        self.kind = encoder.kind
        self.encode_batch = encode_batch
        self.store = TensorStore(Path(cache_dir), self.key_parts(), prefix=f"world-{encoder.kind}")
        self._files: dict[str, tuple[str, str, dict[int, int]]] = {}  # clip -> (item, fp, frame->row)
        self._loaded: OrderedDict[str, torch.Tensor] = OrderedDict()  # small LRU of open files
        self.max_open = 32

    @property
    def key(self) -> str:
        return self.store.key

    def key_parts(self) -> dict[str, Any]:
        return {"encoder": self.encoder.fingerprint(), "kind": self.encoder.kind,
                "tokens": self.encoder.tokens_per_frame, **self.view.settings()}

    def _fingerprint(self, clip: Clip) -> str:
        return clip_fingerprint(clip.path, ("anno", *(f"camera/{c}" for c in self.view.folders)))

    def prepare(self, index: Sequence[tuple[Clip | Path | str, int]], progress: bool = True,
                require: bool = False) -> PrepareStats:
        """Make sure every (clip, frame) has its targets on disk; computes only what is
        missing (`require`: a missing one is a NotPreparedError instead)."""
        t0 = time.perf_counter()
        by_clip: dict[str, tuple[Clip | Path | str, set[int]]] = {}
        for clip, frame in index:
            path = str(Path(clip.path if isinstance(clip, Clip) else clip).resolve())
            by_clip.setdefault(path, (clip, set()))[1].add(int(frame))
        stats = PrepareStats(clips=len(by_clip), samples=sum(len(f) for _, f in by_clip.values()))
        opened = {}
        for path, (clip_ref, frames) in by_clip.items():  # fail before any encoding, naming clip and frame
            opened[path] = as_clip(clip_ref, self.view)
            for t in sorted(frames):
                self.views.check(opened[path], t)
        bar = tqdm(by_clip.items(), desc=f"world targets ({self.kind})", unit="clip", disable=not progress)
        for path, (_, frames) in bar:
            clip = opened[path]
            item = f"{dataset_tag(clip.path)}/{clip.name}"
            fp = self._fingerprint(clip)
            have = self.store.load(item, fp)
            rows = {int(f): i for i, f in enumerate(have["frames"].tolist())} if have else {}
            missing = sorted(frames - set(rows))
            if missing and require:
                raise NotPreparedError(f"world targets ({self.kind}): {clip.path}: {len(missing)} frames "
                                       f"(first {missing[0]}) not cached in {self.store.dir}")
            if missing:
                data, n_img = self._compute(clip, missing)
                stats.samples_computed += len(missing)
                stats.images_encoded += n_img
                stats.clips_computed += 1
                all_frames = sorted(set(rows) | set(missing))
                merged = self._merge(have, rows, missing, data, all_frames)
                self.store.save(item, fp, {"frames": torch.tensor(all_frames, dtype=torch.long),
                                           "targets": merged})
                rows = {f: i for i, f in enumerate(all_frames)}
                self._loaded.pop(path, None)
            self._files[path] = (item, fp, rows)
            bar.set_postfix(computed=stats.samples_computed, refresh=False)
        stats.seconds = time.perf_counter() - t0
        log.info("%s (cache %s)", stats, self.store.dir)
        return stats

    def _compute(self, clip: Clip, frames: list[int]) -> tuple[torch.Tensor, int]:
        """Encode the target images of `frames`: [n, F, T, D] fp16 or [n, F, T] int16.
        Images shared between samples (front view: frame t+5 of sample t is frame t of sample
        t+5) are encoded once."""
        pairs = [self.views.pairs(clip, t) for t in frames]
        unique = sorted({p for ps in pairs for p in ps})
        out: dict[tuple[int, int], torch.Tensor] = {}
        for i in range(0, len(unique), self.encode_batch):
            chunk = unique[i:i + self.encode_batch]
            imgs = np.stack([self.views.image(clip, src, ref) for src, ref in chunk])  # [B, H, W, 3]
            enc = self._storage(self.encoder.encode(imgs))  # [B, T, D] fp16 | [B, T] int16
            out.update(zip(chunk, enc, strict=True))
        return torch.stack([torch.stack([out[p] for p in ps]) for ps in pairs]), len(unique)

    def _storage(self, data: torch.Tensor) -> torch.Tensor:
        if self.kind == "codes":
            if data.numel() and int(data.max()) > torch.iinfo(torch.int16).max:
                raise ValueError(f"codebook index {int(data.max())} does not fit the int16 cache")
            return data.to(torch.int16)
        return data.to(torch.float16)

    @staticmethod
    def _merge(have: dict[str, torch.Tensor] | None, rows: dict[int, int], missing: list[int],
               data: torch.Tensor, all_frames: list[int]) -> torch.Tensor:
        if not have:
            return data
        new = {f: i for i, f in enumerate(missing)}
        return torch.stack([have["targets"][rows[f]] if f in rows else data[new[f]] for f in all_frames])

    def get(self, clip: Clip | Path | str, frame: int) -> torch.Tensor:
        """The sample's targets: float32 [F, T, D] (features) or int64 [F, T] (codes)."""
        path = str(Path(clip.path if isinstance(clip, Clip) else clip).resolve())
        entry = self._files.get(path)
        if entry is None or int(frame) not in entry[2]:
            raise KeyError(f"world targets of {path} frame {frame} were not prepared: "
                           f"call WorldTargets.prepare(index) with this sample first")
        item, fp, rows = entry
        targets = self._loaded.get(path)
        if targets is None:
            data = self.store.load(item, fp)
            if data is None:
                raise CacheError(f"{self.store.path(item, fp)}: cache file vanished after prepare; "
                                 f"rerun prepare (it recomputes this clip)")
            targets = data["targets"]
            self._loaded[path] = targets
            if len(self._loaded) > self.max_open:
                self._loaded.popitem(last=False)
        else:
            self._loaded.move_to_end(path)
        x = targets[rows[int(frame)]]
        return x.long() if self.kind == "codes" else x.float()

    def __getstate__(self) -> dict[str, Any]:
        # DataLoader workers only read: leave the encoder (maybe a 300M-parameter ViT) and the
        # open files behind.
        state = self.__dict__.copy()
        state["encoder"] = None
        state["_loaded"] = OrderedDict()
        return state
