"""Shared tiny configurations and synthetic samples for the model tests, and the config tests.

The tiny test model (hidden 64, 2 + 2 layers, 56 x 56 images, a 32 x 16 m grid of 1 m
cells) builds in well under a second and keeps every test to a few seconds on 2 cores.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from deepsight.model.config import (
    ActionTokenConfig,
    ConfigError,
    DeepSightConfig,
    LossWeights,
    ModelConfig,
    WorldSpec,
)
from deepsight.model.deepsight import DeepSightModel

CAMS, HIST, SIZE = 2, 2, 56
GRID = {"x_min": -4.0, "x_max": 28.0, "y_min": -8.0, "y_max": 8.0, "cell": 1.0}
WORLD = {"features": WorldSpec("features", frames=2, tokens_per_frame=3, dim=8),
         "codes": WorldSpec("codes", frames=2, tokens_per_frame=3, codebook_size=16),
         "none": WorldSpec("none")}


def tiny_cfg(tmp: Path, world: str = "features", cot: bool = True, scheme: str = "grid",
             loss: LossWeights | None = None, order: str = "near_first", **model: object) -> DeepSightConfig:
    m = ModelConfig(tokenizer_cache=str(tmp / "tok"), tiny_hidden=64, tiny_heads=4, tiny_kv_heads=2,
                    tiny_layers=2, tiny_intermediate=128, tiny_vision_hidden=32, tiny_vision_layers=2,
                    tiny_vision_heads=2, tiny_vision_intermediate=64, tiny_vocab=512, image_height=SIZE,
                    image_width=SIZE, history_frames=HIST, cot=cot, max_cot_tokens=24, **model)
    return DeepSightConfig(model=m, world=replace(WORLD[world]), actions=ActionTokenConfig(scheme=scheme, order=order, **GRID),
                           loss=loss or LossWeights())


def tiny_model(tmp: Path, seed: int = 0, **kw: object) -> DeepSightModel:
    torch.manual_seed(seed)
    return DeepSightModel.from_config(tiny_cfg(tmp, **kw))


def make_sample(i: int, cfg: DeepSightConfig, rng: np.random.Generator | None = None,
                cot: str | None | bool = True) -> dict:
    """A synthetic sample with every key of docs/data_format.md, waypoints inside the grid.
    cot=True alternates a hard text (odd i) and None (even i)."""
    rng = rng or np.random.default_rng(i)
    s = {"clip": f"Synthetic_Embedded_Route{i}_Weather0", "frame": 20 + i,
         "images": rng.integers(0, 256, (CAMS, SIZE, SIZE, 3), dtype=np.uint8),
         "history": rng.integers(0, 256, (4, SIZE, SIZE, 3), dtype=np.uint8),
         "speed": float(rng.uniform(1, 8)), "acceleration": rng.normal(size=2).astype(np.float32),
         "target_point": rng.uniform(-10, 30, 2).astype(np.float32), "command": int(rng.choice([1, 2, 3, 4])),
         "waypoints": np.stack([np.linspace(2, 12, 4) + rng.uniform(-1, 1), rng.uniform(-3, 3, 4)], 1)
         .astype(np.float32),
         "past_waypoints": -np.stack([np.linspace(2, 8, 4), np.zeros(4)], 1).astype(np.float32)}
    far = np.random.default_rng(1000 + i)  # its own stream: the keys above keep their values
    s["far_point"], s["command_far"] = far.uniform(-20, 50, 2).astype(np.float32), int(far.choice([1, 2, 3, 4]))
    s["cot"] = ("Hard. Red light ahead, so stop." if i % 2 else None) if cot is True else cot
    w = cfg.world
    if w.mode == "features":
        s["world_target"] = torch.tensor(rng.normal(size=(w.frames, w.tokens_per_frame, w.dim)), dtype=torch.float32)
    elif w.mode == "codes":
        s["world_target"] = torch.tensor(rng.integers(0, w.codebook_size, (w.frames, w.tokens_per_frame)))
    return s


# -- config tests -------------------------------------------------------------------------
def test_config_from_dict_names_unknown_keys():
    cfg = DeepSightConfig.from_dict({"model": {"backbone": "tiny", "cot": False},
                                     "world": {"mode": "features", "frames": 1, "tokens_per_frame": 4, "dim": 8},
                                     "loss": {"world": 0.5}})
    assert cfg.model.cot is False and cfg.world.num_tokens == 4 and cfg.loss.world == 0.5
    assert cfg.actions.scheme == "grid" and cfg.actions.cell == 0.5
    with pytest.raises(ConfigError, match=r"model: unknown key\(s\) \['hiden'\]"):
        DeepSightConfig.from_dict({"model": {"hiden": 3}})
    with pytest.raises(ConfigError, match="unknown config group"):
        DeepSightConfig.from_dict({"trainer": {}})


def test_config_from_omegaconf():
    from omegaconf import OmegaConf

    node = OmegaConf.create({"model": {"image_height": 56}, "world": {"mode": "codes", "codebook_size": 32}})
    cfg = DeepSightConfig.from_dict(node)
    assert cfg.model.image_height == 56 and cfg.world.codebook_size == 32


@pytest.mark.parametrize("bad,match", [
    ({"model": {"backbone": "qwen7b"}}, "model.backbone"),
    ({"model": {"image_height": 90}}, "multiple of 28"),
    ({"world": {"mode": "features"}}, "world.dim is required"),
    ({"world": {"mode": "codes"}}, "world.codebook_size is required"),
    ({"world": {"mode": "latent"}}, "world.mode"),
    ({"actions": {"cell": 0.3}}, "whole number"),
    ({"actions": {"scheme": "pixel_offset", "offset_values": 510}}, "odd"),
    ({"model": {"tiny_hidden": 72, "tiny_heads": 4}}, "multiple of 16"),
    ({"model": {"tiny_vocab": 256}}, "256 byte symbols"),
    ({"model": {"pretrained": "/models/qwen"}}, "needs backbone qwen2_5_vl_3b"),
    ({"model": {"action_init": "zeros"}}, "model.action_init"),
])
def test_config_rejects_bad_values(bad, match):
    with pytest.raises(ConfigError, match=match):
        DeepSightConfig.from_dict(bad)


def test_world_spec_from_a_target_encoder():
    from types import SimpleNamespace

    dino = SimpleNamespace(kind="features", tokens_per_frame=17, dim=128)
    vq = SimpleNamespace(kind="codes", tokens_per_frame=64, codebook_size=256)
    assert WorldSpec.from_encoder(dino, frames=5) == WorldSpec("features", 5, 17, dim=128)
    assert WorldSpec.from_encoder(vq, frames=1) == WorldSpec("codes", 1, 64, codebook_size=256)
    assert WorldSpec.from_encoder(None, frames=5).mode == "none"
    assert WorldSpec.from_encoder(dino, frames=5).num_tokens == 85
