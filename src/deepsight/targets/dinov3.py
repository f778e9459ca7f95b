"""DINOv3 target encoder (transformers' DINOv3ViTModel), its configs and the DINO projection head.

Targets are the last hidden state (after the final norm) without the register tokens:
[N, 1 + patches, D] = CLS + patch tokens, as DeepSight's released code uses them. The real
ViT-L/16 (1024-d, 16 x 16 patches at 256 px, T = 257) loads from a local folder; the embedded
default is the same architecture at small size, pretrained here by DINO self-distillation
(`deepsight.targets.pretrain`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from transformers import DINOv3ViTConfig, DINOv3ViTModel

from deepsight.targets.base import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    ConfigError,
    hash_weights,
    resize_batch,
    resolve_device,
    stable_hash,
    to_pixels,
)


@dataclass(frozen=True)
class DinoPretrainConfig:
    """DINO self-distillation (mirrors world.encoder.pretrain in conf/world/dinov3.yaml)."""

    clips: str | None = None  # folder of clips whose BEV renders it trains on
    steps: int = 600
    batch: int = 32
    lr: float = 5.0e-4
    weight_decay: float = 0.04
    warmup_steps: int = 60
    out_dim: int = 1024  # prototypes of the DINO head
    head_hidden: int = 256
    bottleneck: int = 64
    student_temp: float = 0.1
    teacher_temp: float = 0.04  # sharpening
    centering: str = "ema"  # teacher centring: ema (DINO) | sinkhorn (DINOv2/v3)
    center_momentum: float = 0.9  # of the ema centre
    momentum: float = 0.99  # EMA teacher momentum at step 0; cosine schedule to 1.0
    freeze_last_layer_steps: int = 30
    ibot_weight: float = 1.0  # masked-patch distillation (trains the patch tokens); 0: off
    mask_ratio: tuple[float, float] = (0.1, 0.5)
    koleo_weight: float = 0.1  # spreads the CLS features; 0: off
    local_crops: int = 4
    local_size: int = 32  # px; 2 x 2 patches
    global_scale: tuple[float, float] = (0.5, 1.0)  # crop area fractions
    local_scale: tuple[float, float] = (0.1, 0.4)
    rotate_deg: float = 15.0  # heading noise; no flips (left/right traffic matters)
    max_images: int = 4000  # renders sampled evenly from the clips
    holdout: float = 0.2  # fraction of clips held out for the feature probe
    seed: int = 0


@dataclass(frozen=True)
class DinoV3EncoderConfig:
    """Mirrors world.encoder in conf/world/dinov3.yaml."""

    kind: str = "dinov3"
    pretrained: str | None = None  # local folder with real weights (from_pretrained, offline)
    image_size: int = 64  # input px (square); 256 for the real ViT-L/16
    patch_size: int = 16
    hidden_size: int = 128
    layers: int = 4
    heads: int = 4
    registers: int = 4
    batch_size: int = 64  # images per encode forward
    device: str = "auto"  # where encode runs: auto (GPU if any) | cpu | cuda | cuda:1 ...
    require_cached: bool = False  # fail instead of pretraining when no cached weights exist
    pretrain: DinoPretrainConfig = field(default_factory=DinoPretrainConfig)

    def vit_config(self) -> DINOv3ViTConfig:
        if self.hidden_size % self.heads or (self.hidden_size // self.heads) % 4:
            raise ConfigError(f"world.encoder: hidden_size {self.hidden_size} / heads {self.heads} must "
                              f"give a head size divisible by 4 (2-D RoPE)")
        if self.image_size % self.patch_size:
            raise ConfigError(f"world.encoder.image_size {self.image_size} is not a multiple of "
                              f"patch_size {self.patch_size}")
        return DINOv3ViTConfig(
            image_size=self.image_size, patch_size=self.patch_size, hidden_size=self.hidden_size,
            intermediate_size=4 * self.hidden_size, num_hidden_layers=self.layers,
            num_attention_heads=self.heads, num_register_tokens=self.registers,
        )

    def arch(self) -> dict[str, Any]:
        """What defines the embedded encoder's weights (not the batch size or the cache flag)."""
        d = asdict(self)
        for k in ("pretrained", "batch_size", "device", "require_cached"):
            d.pop(k)
        d["pretrain"].pop("clips")
        return d


class DinoV3Target:
    """A frozen DINOv3ViTModel as a world-target encoder: uint8 [N, H, W, 3] -> [N, 1 + P, D]."""

    kind = "features"

    def __init__(self, model: DINOv3ViTModel, image_size: int, batch_size: int = 64,
                 mean: tuple[float, ...] = IMAGENET_MEAN, std: tuple[float, ...] = IMAGENET_STD,
                 source: str = "", device: str = "cpu"):
        self.device = resolve_device(device)
        self.model = model.eval().requires_grad_(False).to(self.device)
        c = model.config
        if image_size % c.patch_size:
            raise ConfigError(f"image_size {image_size} is not a multiple of the model's patch size {c.patch_size}")
        self.image_size, self.batch_size = int(image_size), int(batch_size)
        self.mean, self.std = tuple(mean), tuple(std)
        self.registers = int(c.num_register_tokens)
        self.dim = int(c.hidden_size)
        self.patches = (self.image_size // c.patch_size) ** 2
        self.tokens_per_frame = 1 + self.patches  # CLS + patches (registers dropped)
        self.source = source  # where the weights came from, for logs
        self._fingerprint: str | None = None

    @classmethod
    def from_config(cls, cfg: DinoV3EncoderConfig) -> DinoV3Target:
        """The configured architecture with fresh (seeded) random weights."""
        torch.manual_seed(cfg.pretrain.seed)
        return cls(DINOv3ViTModel(cfg.vit_config()), cfg.image_size, cfg.batch_size, source="random init",
                   device=cfg.device)

    @classmethod
    def from_pretrained(cls, path: str | Path, image_size: int, batch_size: int = 64,
                        device: str = "cpu") -> DinoV3Target:
        """Weights from a local folder (config.json + safetensors, as save_pretrained writes);
        never the hub. Uses the folder's preprocessor mean/std when it has one."""
        path = Path(path)
        if not (path / "config.json").is_file():
            raise FileNotFoundError(f"{path}: no DINOv3 weights here (config.json missing); "
                                    f"world.encoder.pretrained must name a local folder")
        model = DINOv3ViTModel.from_pretrained(str(path), local_files_only=True)
        mean, std = IMAGENET_MEAN, IMAGENET_STD
        pre = path / "preprocessor_config.json"
        if pre.is_file():
            p = json.loads(pre.read_text())
            mean, std = tuple(p.get("image_mean", mean)), tuple(p.get("image_std", std))
        return cls(model, image_size, batch_size, mean, std, source=str(path), device=device)

    @torch.no_grad()
    def features(self, images: np.ndarray) -> torch.Tensor:
        """All tokens of uint8 [N, H, W, 3]: [N, 1 + registers + P, D] (float32)."""
        x = resize_batch(images, self.image_size)
        outs = [self.model(pixel_values=to_pixels(x[i:i + self.batch_size], self.mean, self.std).to(self.device))
                .last_hidden_state.float().cpu() for i in range(0, len(x), self.batch_size)]
        return torch.cat(outs)

    def encode(self, images: np.ndarray) -> torch.Tensor:
        """uint8 [N, H, W, 3] -> float32 [N, 1 + P, D]: CLS and patch tokens, registers dropped."""
        h = self.features(images)
        return torch.cat([h[:, :1], h[:, 1 + self.registers:]], dim=1)

    def fingerprint(self) -> str:
        if self._fingerprint is None:
            # not the folder it was loaded from (_name_or_path), nor the library version:
            # the same weights read from a moved cache must keep their cached targets
            config = {k: v for k, v in self.model.config.to_dict().items()
                      if k not in ("_name_or_path", "transformers_version")}
            self._fingerprint = stable_hash({
                "model": "dinov3", "config": config, "image_size": self.image_size,
                "mean": self.mean, "std": self.std, "weights": hash_weights(self.model)})
        return self._fingerprint


class DinoHead(nn.Module):
    """DINO projection head: MLP -> L2-normalised bottleneck -> weight-normalised prototypes.
    BatchNorm in the MLP (DINO's `use_bn` option): a small ViT at init gives nearly the same
    CLS vector for every BEV map (cosine ~0.97); removing the batch mean lets the teacher
    tell samples apart from the first step instead of emitting uniform targets."""

    def __init__(self, dim: int, out_dim: int, hidden: int = 256, bottleneck: int = 64):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.BatchNorm1d(hidden), nn.GELU(),
                                 nn.Linear(hidden, hidden), nn.BatchNorm1d(hidden), nn.GELU(),
                                 nn.Linear(hidden, bottleneck))
        self.last = nn.utils.parametrizations.weight_norm(nn.Linear(bottleneck, out_dim, bias=False))
        # DINO fixes the prototype norms to 1 (the scale is the temperature's job)
        self.last.parametrizations.weight.original0.data.fill_(1.0)
        self.last.parametrizations.weight.original0.requires_grad_(False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # [B, dim] -> [B, out_dim] logits
        return self.last(F.normalize(self.mlp(x), dim=-1))
