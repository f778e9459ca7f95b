"""What every world-target encoder shares: the protocol, config parsing, hashing, image prep.

A target encoder turns uint8 RGB frames [N, H, W, 3] into either features float [N, T, D]
(`kind == "features"`, DINOv3) or codebook indices long [N, T] (`kind == "codes"`, VQ-VAE).
It is frozen: `encode` runs in eval mode without gradients, in batches.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import cv2
import numpy as np
import torch

from deepsight.cache import hash_weights, stable_hash  # noqa: F401 (re-exported)
from deepsight.config import ConfigError, from_dict, to_plain  # noqa: F401 (re-exported)

# DINOv3's LVD-1689M weights use the ImageNet statistics (its preprocessor config says so).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@runtime_checkable
class TargetEncoder(Protocol):
    kind: str  # "features" | "codes"
    tokens_per_frame: int  # T

    def encode(self, images: np.ndarray) -> torch.Tensor: ...  # uint8 [N,H,W,3] -> [N,T,D] | [N,T]

    def fingerprint(self) -> str: ...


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
