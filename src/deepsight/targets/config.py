"""The `world` config group (conf/world/*.yaml) as typed records, and its structured
configs: each world file starts from `<name>_schema` (registered here in Hydra's
ConfigStore), whose keys, types and defaults come from the records that consume them
(ViewConfig, DinoV3EncoderConfig, VQVAEConfig), so the YAML files hold only what they set
and `world.frames=abc` fails when the config is composed."""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore

from deepsight.config import schema_node
from deepsight.targets.base import ConfigError, from_dict, to_plain
from deepsight.targets.dinov3 import DinoV3EncoderConfig
from deepsight.targets.views import ViewConfig
from deepsight.targets.vqvae import VQVAEConfig

MODES = {"features": ("dinov3", DinoV3EncoderConfig), "codes": ("vqvae", VQVAEConfig)}
VIEW_KEYS = ("frames", "start", "view", "source", "bev", "fill")


@dataclass(frozen=True)
class WorldTargetConfig:
    """The `world` group parsed: what the world targets show (view), which encoder makes
    them, cached where. (The model's side, what it predicts, is `deepsight.model.WorldSpec`.)"""

    name: str
    mode: str  # features | codes | none
    view: ViewConfig | None
    encoder: DinoV3EncoderConfig | VQVAEConfig | None
    cache_dir: Path | None


def world_target_config(cfg: Any, theta_offset: float = 0.0, clip_format: str = "embedded") -> WorldTargetConfig:
    """Parse the `world` node (DictConfig or dict). `theta_offset` and `clip_format` are
    data.theta_offset and data.format (how the clips' poses are read)."""
    d = dict(to_plain(cfg) or {})
    name, mode = d.pop("name", None), d.pop("mode", None)
    if mode == "none":
        return WorldTargetConfig(str(name), "none", None, None, None)
    if mode not in MODES:
        raise ConfigError(f"world.mode={mode!r}: must be one of {sorted(MODES) + ['none']}")
    kind, enc_cls = MODES[mode]
    view = from_dict(ViewConfig, {k: d.pop(k) for k in VIEW_KEYS if k in d}
                     | {"theta_offset": theta_offset, "clip_format": clip_format}, "world")
    if "cache_dir" not in d:
        raise ConfigError("world.cache_dir: missing (e.g. ${paths.cache}/targets)")
    cache_dir = Path(d.pop("cache_dir"))
    enc = d.pop("encoder", None) or {}
    if d:
        raise ConfigError(f"world: unknown key(s) {sorted(d)}")
    if enc.get("kind", kind) != kind:
        raise ConfigError(f"world.encoder.kind={enc.get('kind')!r} does not fit world.mode={mode!r} "
                          f"(expects {kind!r})")
    return WorldTargetConfig(str(name), mode, view, from_dict(enc_cls, enc, "world.encoder"), cache_dir)


def _schema(name: str, mode: str, encoder: type | None) -> type:
    """The dataclass a world file starts from: name, mode, the view keys of ViewConfig
    (without theta_offset and clip_format, which come from data), cache_dir and the encoder's record."""
    fields: list[tuple[str, Any, Any]] = [("name", str, dataclasses.field(default=name)),
                                          ("mode", str, dataclasses.field(default=mode))]
    if encoder is not None:
        hints = typing.get_type_hints(ViewConfig)
        for f in dataclasses.fields(ViewConfig):
            if f.name in VIEW_KEYS:
                default = (dataclasses.field(default=f.default) if f.default is not dataclasses.MISSING
                           else dataclasses.field(default_factory=f.default_factory))
                fields.append((f.name, hints[f.name], default))
        fields += [("cache_dir", str, dataclasses.field(default="${paths.cache}/targets")),
                   ("encoder", encoder, dataclasses.field(default_factory=encoder))]
    return dataclasses.make_dataclass(f"World{name.title()}Schema", fields)


for _name, _mode, _enc in (("dinov3", "features", DinoV3EncoderConfig), ("vae", "codes", VQVAEConfig),
                           ("none", "none", None)):
    ConfigStore.instance().store(group="world", name=f"{_name}_schema", node=schema_node(_schema(_name, _mode, _enc)))
