"""What every world-target encoder shares: the protocol, config parsing, hashing, image prep.

A target encoder turns uint8 RGB frames [N, H, W, 3] into either features float [N, T, D]
(`kind == "features"`, DINOv3) or codebook indices long [N, T] (`kind == "codes"`, VQ-VAE).
It is frozen: `encode` runs in eval mode without gradients, in batches.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import typing
from collections.abc import Mapping
from typing import Any, Protocol, TypeVar, runtime_checkable

import cv2
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

# DINOv3's LVD-1689M weights use the ImageNet statistics (its preprocessor config says so).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class ConfigError(ValueError):
    """A config key that is unknown, missing or out of range; the message names the key."""


@runtime_checkable
class TargetEncoder(Protocol):
    kind: str  # "features" | "codes"
    tokens_per_frame: int  # T

    def encode(self, images: np.ndarray) -> torch.Tensor: ...  # uint8 [N,H,W,3] -> [N,T,D] | [N,T]

    def fingerprint(self) -> str: ...


def stable_hash(obj: Any, n: int = 16) -> str:
    """A short hex digest of a JSON-able object that does not depend on dict order."""
    blob = json.dumps(obj, sort_keys=True, default=str, separators=(",", ":")).encode()
    return hashlib.blake2b(blob, digest_size=16).hexdigest()[:n]


def hash_weights(module: torch.nn.Module) -> str:
    """Digest of every parameter and buffer (names, dtypes, shapes and bytes)."""
    h = hashlib.blake2b(digest_size=16)
    for name, t in sorted(module.state_dict().items()):
        t = t.detach().cpu().contiguous().reshape(-1)
        h.update(f"{name}:{t.dtype}:{tuple(t.shape)}".encode())
        h.update(t.view(torch.uint8).numpy().tobytes())  # byte view works for bf16 too
    return h.hexdigest()


T = TypeVar("T")


def to_plain(cfg: Any) -> Any:
    """OmegaConf nodes -> plain dicts/lists (resolved); anything else unchanged."""
    if isinstance(cfg, DictConfig) or OmegaConf.is_config(cfg):
        return OmegaConf.to_container(cfg, resolve=True)
    return cfg


def from_dict(cls: type[T], data: Mapping[str, Any] | None, where: str) -> T:
    """Build dataclass `cls` from a (resolved) mapping; unknown keys are an error naming
    `where.key`, missing keys take the dataclass default. Nested dataclass fields recurse."""
    data = dict(to_plain(data) or {})
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known: {sorted(names)}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, value in data.items():
        sub = _nested_dataclass(hints[name])
        if sub is not None and isinstance(value, Mapping):
            value = from_dict(sub, value, f"{where}.{name}")
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[name] = value
    return cls(**kwargs)


def _nested_dataclass(t: Any) -> type | None:
    """The dataclass in a field type such as `Foo` or `Foo | None`, else None."""
    for c in (t, *typing.get_args(t)):
        if dataclasses.is_dataclass(c):
            return c
    return None


def resolve_device(device: str) -> torch.device:
    """world.encoder.device: "auto" is the GPU when there is one, else the CPU."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def resize_batch(images: np.ndarray, size: int) -> np.ndarray:
    """uint8 [N, H, W, 3] -> uint8 [N, size, size, 3]. INTER_AREA: the usual downscale, which
    averages instead of aliasing thin lane markings away."""
    if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != np.uint8:
        raise ValueError(f"expected uint8 images [N, H, W, 3], got {images.dtype} {images.shape}")
    if images.shape[1:3] == (size, size):
        return images
    interp = cv2.INTER_AREA if min(images.shape[1:3]) >= size else cv2.INTER_LINEAR
    return np.stack([cv2.resize(im, (size, size), interpolation=interp) for im in images])


def to_pixels(images: np.ndarray, mean: tuple[float, ...], std: tuple[float, ...]) -> torch.Tensor:
    """uint8 [N, H, W, 3] -> normalised float [N, 3, H, W]."""
    x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float() / 255.0
    m = torch.tensor(mean).view(1, 3, 1, 1)
    s = torch.tensor(std).view(1, 3, 1, 1)
    return (x - m) / s
