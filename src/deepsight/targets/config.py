"""The `world` config group (conf/world/*.yaml) as typed records."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from deepsight.targets.base import ConfigError, from_dict, to_plain
from deepsight.targets.dinov3 import DinoV3EncoderConfig
from deepsight.targets.views import ViewConfig
from deepsight.targets.vqvae import VQVAEConfig

MODES = {"features": ("dinov3", DinoV3EncoderConfig), "codes": ("vqvae", VQVAEConfig)}
VIEW_KEYS = ("frames", "view", "source", "bev", "fill")


@dataclass(frozen=True)
class WorldSpec:
    """One world-target setting: what to encode (view), with what (encoder), cached where."""

    name: str
    mode: str  # features | codes | none
    view: ViewConfig | None
    encoder: DinoV3EncoderConfig | VQVAEConfig | None
    cache_dir: Path | None


def world_spec(cfg: Any, theta_offset: float = 0.0) -> WorldSpec:
    """Parse the `world` node (DictConfig or dict). `theta_offset` is data.theta_offset."""
    d = dict(to_plain(cfg) or {})
    name, mode = d.pop("name", None), d.pop("mode", None)
    if mode == "none":
        return WorldSpec(str(name), "none", None, None, None)
    if mode not in MODES:
        raise ConfigError(f"world.mode={mode!r}: must be one of {sorted(MODES) + ['none']}")
    kind, enc_cls = MODES[mode]
    view = from_dict(ViewConfig, {k: d.pop(k) for k in VIEW_KEYS if k in d} | {"theta_offset": theta_offset},
                     "world")
    if "cache_dir" not in d:
        raise ConfigError("world.cache_dir: missing (e.g. ${paths.cache}/targets)")
    cache_dir = Path(d.pop("cache_dir"))
    enc = d.pop("encoder", None) or {}
    if d:
        raise ConfigError(f"world: unknown key(s) {sorted(d)}")
    if enc.get("kind", kind) != kind:
        raise ConfigError(f"world.encoder.kind={enc.get('kind')!r} does not fit world.mode={mode!r} "
                          f"(expects {kind!r})")
    return WorldSpec(str(name), mode, view, from_dict(enc_cls, enc, "world.encoder"), cache_dir)
