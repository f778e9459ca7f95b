"""The LightningDataModule: clips -> train/val samples -> model batches."""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable, Sequence
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, RandomSampler, Sampler, WeightedRandomSampler

from deepsight.conventions import WAYPOINTS
from deepsight.data.clips import Clip
from deepsight.data.samples import SampleBuilder, SampleKey, index_samples


def scenario_of(clip: Clip) -> str:
    """The clip's scenario type (meta.json, else the Bench2Drive folder name)."""
    if clip.meta.get("scenario"):
        return str(clip.meta["scenario"])
    m = re.match(r"^(.+?)_[A-Za-z0-9]+_Route\d+_Weather\d+$", clip.name)
    return m.group(1) if m else clip.name


def split_clips(clips: Sequence[Clip], val_fraction: float) -> tuple[list[int], list[int]]:
    """Deterministic split by clip (never by frame: neighbouring frames are near copies),
    stratified by scenario type so validation sees every type that has 2+ clips. Clips that
    carry a fixed role (meta["split"] = "train" / "val": a benchmark's official split, e.g.
    nuScenes' data.split=trainval) are split by it instead, and `val_fraction` is unused."""
    roles = [c.meta.get("split") for c in clips]
    if any(r is not None for r in roles):
        bad = sorted({str(r) for r in roles if r not in ("train", "val")})
        if bad:
            raise ValueError(f"clips with a fixed split role must all be 'train' or 'val'; found {bad} "
                             f"(e.g. {next(c.name for c, r in zip(clips, roles, strict=True) if str(r) in bad)})")
        return [i for i, r in enumerate(roles) if r == "train"], [i for i, r in enumerate(roles) if r == "val"]
    by_type: dict[str, list[int]] = {}
    for i, c in enumerate(clips):
        by_type.setdefault(scenario_of(c), []).append(i)
    train, val = [], []
    for idx in by_type.values():
        idx = sorted(idx, key=lambda i: hashlib.sha1(clips[i].name.encode()).hexdigest())
        n_val = round(len(idx) * val_fraction) if len(idx) > 1 else 0
        n_val = max(n_val, 1) if len(idx) > 1 and val_fraction > 0 else n_val
        val += idx[:n_val]
        train += idx[n_val:]
    if not val and val_fraction > 0 and len(train) > 1:
        val.append(train.pop())
    return sorted(train), sorted(val)


class SampleDataset(Dataset):
    def __init__(self, keys: Sequence[SampleKey], builder: SampleBuilder):
        self.keys, self.builder = list(keys), builder

    def __len__(self) -> int:
        return len(self.keys)

    def __getitem__(self, i: int) -> dict[str, Any]:
        return self.builder(self.keys[i])


def select_keys(clips: Sequence[Clip], stride: int = 1,
                keep: Callable[[Clip, int], bool] | None = None,
                pad_history: bool = False, extra: Sequence[SampleKey] = (),
                waypoints: int = WAYPOINTS) -> tuple[list[SampleKey], int]:
    """Indexed samples (from frame 0 with `pad_history`) and `extra` keys (e.g. the
    braking frames between them), minus those `keep` rejects (e.g. frames whose CoT
    annotation was rejected); returns the keys and how many were dropped, which the
    caller reports."""
    keys = sorted({*index_samples(clips, stride=stride, history=0 if pad_history else None, waypoints=waypoints),
                   *extra},
                  key=lambda k: (k.clip, k.frame))
    if keep is None:
        return keys, 0
    kept = [k for k in keys if keep(clips[k.clip], k.frame)]
    return kept, len(keys) - len(kept)


class ResumableSampler(Sampler[int]):
    """`base` (a random sampler drawing from torch's global generator when its epoch
    starts), plus what resuming an epoch needs: the generator's state at that start, and
    the batches already trained (`completed()`, the trainer's count, read when the resumed
    epoch starts). A run resumed mid-epoch then sees the rest of the very epoch the
    interrupted run was in; an uninterrupted run draws exactly what `base` alone draws."""

    def __init__(self, base: Sampler[int], batch_size: int, batches_per_epoch: int, completed: Callable[[], int]):
        self.base, self.batch_size, self.batches_per_epoch, self.completed = base, batch_size, batches_per_epoch, completed
        self.epoch_rng: torch.Tensor | None = None  # the global generator's state when this epoch began
        self._resume_rng: torch.Tensor | None = None

    def __len__(self) -> int:
        return len(self.base)

    def resume(self, epoch_rng: torch.Tensor) -> None:
        self._resume_rng = epoch_rng

    def __iter__(self):
        skip, (rng, self._resume_rng) = 0, (self._resume_rng, None)
        done = self.completed() if rng is not None else 0
        if 0 < done < self.batches_per_epoch:  # a checkpoint inside an epoch: redraw it, skip what was trained
            torch.set_rng_state(rng)
            skip = done * self.batch_size
        self.epoch_rng = torch.get_rng_state()
        it = iter(self.base)
        for _ in range(skip):
            next(it)
        yield from it


class ResumableLoader(DataLoader):
    """A DataLoader whose state (Lightning saves it in every checkpoint and restores it
    before the epoch's iterator starts) is its ResumableSampler's epoch generator state.
    Under a distributed sampler (DDP) the state is empty and a resume starts a fresh epoch."""

    def state_dict(self) -> dict[str, Any]:
        rng = self.sampler.epoch_rng if isinstance(self.sampler, ResumableSampler) else None
        return {} if rng is None else {"epoch_rng": rng}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if isinstance(self.sampler, ResumableSampler) and state.get("epoch_rng") is not None:
            self.sampler.resume(state["epoch_rng"])


class DeepSightDataModule(L.LightningDataModule):
    """Serves the given sample keys, split by clip into train and val, through `collate`."""

    def __init__(
        self,
        clips: Sequence[Clip],
        keys: Sequence[SampleKey],
        builder: SampleBuilder,
        collate: Callable[[list[dict]], Any],
        batch_size: int = 8,
        val_batch_size: int | None = None,
        val_fraction: float = 0.1,
        num_workers: int = 0,
        max_val_samples: int | None = None,
        train_weights: Callable[[list[SampleKey]], Sequence[float]] | None = None,
        val_builder: SampleBuilder | None = None,
    ):
        super().__init__()
        self.clips, self.builder, self.collate = list(clips), builder, collate
        self.val_builder = val_builder or builder  # e.g. one that adds the future boxes open-loop metrics use
        self.batch_size, self.val_batch_size = batch_size, val_batch_size or batch_size
        self.num_workers = num_workers
        train_c, val_c = split_clips(self.clips, val_fraction)
        train_set, val_set = set(train_c), set(val_c)
        self.train_keys = [k for k in keys if k.clip in train_set]
        self.val_keys = [k for k in keys if k.clip in val_set]
        if max_val_samples and len(self.val_keys) > max_val_samples:
            # evenly spaced, so every validation clip keeps some frames
            step = len(self.val_keys) / max_val_samples
            self.val_keys = [self.val_keys[int(i * step)] for i in range(max_val_samples)]
        if not self.train_keys:
            raise ValueError(f"no training samples from {len(self.clips)} clips (each needs > 40 frames)")
        # training draws samples with these weights (with replacement) instead of shuffling
        self.train_weights = None if train_weights is None else torch.as_tensor(
            np.asarray(train_weights(self.train_keys), dtype=np.float64))

    def train_dataloader(self) -> DataLoader:
        dataset = SampleDataset(self.train_keys, self.builder)
        # the same draws DataLoader(shuffle=True) makes, or weighted ones with replacement
        base = RandomSampler(dataset) if self.train_weights is None else \
            WeightedRandomSampler(self.train_weights, len(self.train_keys), replacement=True)
        drop_last = len(self.train_keys) > self.batch_size
        per_epoch = len(base) // self.batch_size if drop_last else -(-len(base) // self.batch_size)
        sampler = ResumableSampler(base, self.batch_size, per_epoch, self._batches_completed)
        return ResumableLoader(dataset, batch_size=self.batch_size, sampler=sampler, collate_fn=self.collate,
                               num_workers=self.num_workers, persistent_workers=self.num_workers > 0,
                               drop_last=drop_last)

    def _batches_completed(self) -> int:
        """The training batches of the current epoch the trainer has finished (restored
        from the checkpoint when a run resumes)."""
        return self.trainer.fit_loop.epoch_loop.batch_progress.current.completed if self.trainer else 0

    def val_dataloader(self) -> DataLoader:
        return DataLoader(SampleDataset(self.val_keys, self.val_builder), batch_size=self.val_batch_size,
                          shuffle=False, collate_fn=self.collate, num_workers=self.num_workers,
                          persistent_workers=self.num_workers > 0)
