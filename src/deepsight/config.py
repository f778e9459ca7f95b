"""Config records from Hydra/YAML mappings: one way to build a dataclass from a dict.

Every module's config is a dataclass whose YAML mirror lives in conf/. `from_dict` builds
it from a mapping (or an OmegaConf node), recursing into nested dataclass fields, turning
lists into tuples, and rejecting unknown keys with an error that names where they were.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

from omegaconf import DictConfig, OmegaConf

T = TypeVar("T")

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"  # the project's Hydra configs


class ConfigError(ValueError):
    """A config key that is unknown, missing or out of range; the message names the key."""


def _required(hint: str) -> Any:
    raise ConfigError(f"this key has no default: set {hint}")


# `key: ${required:'key=/path (what it is)'}` in a YAML: a value the user must give. (A
# `???` cannot do this in a group that extends another: merging leaves the value below it.)
if not OmegaConf.has_resolver("required"):
    OmegaConf.register_new_resolver("required", _required)

# `${first:${out},<default>}`: the first value that is not null (oc.select gives back a null).
if not OmegaConf.has_resolver("first"):
    OmegaConf.register_new_resolver("first", lambda *values: next((v for v in values if v is not None), None))


def to_plain(cfg: Any) -> Any:
    """OmegaConf nodes -> plain dicts/lists (resolved); anything else unchanged."""
    if isinstance(cfg, DictConfig) or OmegaConf.is_config(cfg):
        return OmegaConf.to_container(cfg, resolve=True)
    return cfg


def plain_tree(x: Any) -> Any:
    """A deep plain copy: mappings (OmegaConf's too) -> dicts with str keys, sequences ->
    lists; anything else unchanged (what a `dict` field of a record or a route set holds)."""
    if isinstance(x, Mapping) or isinstance(x, DictConfig):
        return {str(k): plain_tree(v) for k, v in x.items()}
    if isinstance(x, list | tuple) or OmegaConf.is_list(x):
        return [plain_tree(v) for v in x]
    return x


def from_dict(cls: type[T], data: Mapping[str, Any] | T | None, where: str) -> T:
    """Dataclass `cls` from a mapping: missing keys take the defaults, unknown keys raise
    ConfigError naming `where.key`; an instance of `cls` passes through."""
    if isinstance(data, cls):
        return data
    data = to_plain(data)
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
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
        elif hints[name] is dict or typing.get_origin(hints[name]) is dict:  # free-form: plain all the way down
            value = plain_tree(value)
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


def schema_node(cls: type, exclude: Sequence[str] = ()) -> DictConfig:
    """The structured config of dataclass `cls` for Hydra's ConfigStore: typed keys and
    defaults from the dataclass (so a YAML file holds only overrides, and a wrong type or
    an unknown key fails at compose time), writable although the dataclass may be frozen
    (frozen records are read-only in OmegaConf, and YAML must merge into them). `exclude`:
    fields the group does not set (another group's key fills them in the record)."""
    if exclude:
        hints = typing.get_type_hints(cls)
        kept = [(f.name, hints[f.name], dataclasses.field(default=f.default, default_factory=f.default_factory))
                for f in dataclasses.fields(cls) if f.name not in exclude]
        cls = dataclasses.make_dataclass(cls.__name__, kept)
    node = OmegaConf.structured(cls)

    def thaw(c: DictConfig) -> None:
        OmegaConf.set_readonly(c, False)
        for _, v in c.items_ex(resolve=False):
            if isinstance(v, DictConfig):
                thaw(v)

    thaw(node)
    return node


def compose(name: str, overrides: Sequence[str] = (), conf_dir: Path = CONF_DIR) -> DictConfig:
    """conf/<name>.yaml with Hydra overrides, inside a running Hydra app (which then must
    search conf/) or outside one. A missing file is named. Composing `train` needs
    deepsight.schemas imported first (it registers the training schemas)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if not (conf_dir / f"{name}.yaml").is_file():
        raise FileNotFoundError(f"{conf_dir / name}.yaml: no such config")
    if GlobalHydra.instance().is_initialized():
        return hydra_compose(name, overrides=list(overrides))
    with initialize_config_dir(str(conf_dir), version_base="1.3"):
        return hydra_compose(name, overrides=list(overrides))
