"""World targets: what DeepSight's world queries learn to predict (paper Sec. 3.2, Eq. 2-3).

For a sample at frame t: the frames t + start, t + start + 0.5 s, .. (`world.start`,
`world.frames`; t + 0 .. 2.0 s by default), BEV renders warped into the ego frame at t
(or front-camera frames), encoded by a frozen encoder:
- `world=dinov3`: DINOv3 features float [F, T, D] (T = CLS + patches; registers dropped);
- `world=vae`: VQ-VAE codebook indices long [F, T] (the FSDrive-style baseline);
- `world=none`: no targets.

    encoder = build_target_encoder(cfg.world)            # None for world=none
    targets = build_world_targets(cfg.world, theta_offset=cfg.data.theta_offset, clip_format=cfg.data.format)
    targets.prepare([(clip, frame), ...])                # computes only what is not cached
    targets.get(clip, frame)                             # [F, T, D] float32 | [F, T] int64
"""

from __future__ import annotations

import logging
from typing import Any

from deepsight.targets.base import ConfigError, TargetEncoder
from deepsight.targets.cache import (
    CacheError,
    PrepareStats,
    TensorStore,
    WorldTargets,
    clip_fingerprint,
)
from deepsight.targets.config import WorldTargetConfig, world_target_config
from deepsight.targets.dinov3 import DinoV3Target
from deepsight.targets.views import TargetViews, ViewConfig, ViewError
from deepsight.targets.vqvae import VQVAETarget

log = logging.getLogger(__name__)

__all__ = [
    "CacheError", "ConfigError", "DinoV3Target", "PrepareStats", "TargetEncoder", "TargetViews",
    "TensorStore", "VQVAETarget", "ViewConfig", "ViewError", "WorldTargetConfig", "WorldTargets",
    "build_target_encoder", "build_world_targets", "clip_fingerprint", "world_target_config",
]


def build_target_encoder(cfg: Any, progress: bool = True, require: bool = False) -> TargetEncoder | None:
    """The frozen encoder the `world` config names; None for world=none.

    With `world.encoder.pretrained` set, loads those local weights. Otherwise uses the encoder
    pretrained on the configured clips (cached under world.cache_dir/encoders), pretraining it
    first when it is not cached, unless `require` or `world.encoder.require_cached` (then it
    fails and names the pretraining command).
    """
    from deepsight.targets.pretrain import ensure_encoder  # heavy (training code): on demand

    spec = cfg if isinstance(cfg, WorldTargetConfig) else world_target_config(cfg)
    if spec.mode == "none":
        return None
    enc = spec.encoder
    path = enc.pretrained or ensure_encoder(spec, progress=progress, require=require)
    if spec.mode == "features":
        target = DinoV3Target.from_pretrained(path, enc.image_size, enc.batch_size, device=enc.device)
    else:
        target = VQVAETarget.load(path, enc.batch_size, device=enc.device)
    log.info("world targets: %s encoder from %s, T=%d per frame", spec.mode, target.source,
             target.tokens_per_frame)
    return target


def build_world_targets(cfg: Any, theta_offset: float = 0.0, progress: bool = True,
                        require: bool = False, clip_format: str = "embedded") -> WorldTargets | None:
    """Encoder + view + cache folder from the `world` config; None for world=none.
    `theta_offset` and `clip_format` are data.theta_offset and data.format."""
    spec = world_target_config(cfg, theta_offset=theta_offset, clip_format=clip_format)
    encoder = build_target_encoder(spec, progress=progress, require=require)
    if encoder is None:
        return None
    return WorldTargets(encoder, spec.view, spec.cache_dir / "features")
