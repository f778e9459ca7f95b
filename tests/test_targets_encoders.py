"""Target encoders: shapes, registers dropped, determinism, fingerprints, local weights,
the VQ-VAE round trip, the factory and the world configs."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from transformers import DINOv3ViTConfig, DINOv3ViTModel

from deepsight.targets import build_target_encoder, world_target_config
from deepsight.targets.base import ConfigError
from deepsight.targets.dinov3 import DinoV3EncoderConfig, DinoV3Target
from deepsight.targets.views import ViewConfig
from deepsight.targets.vqvae import VQVAE, Codebook, VQVAEConfig, VQVAETarget

CONF = Path(__file__).resolve().parents[1] / "conf"


pytestmark = pytest.mark.usefixtures("single_thread")  # tiny tensors: one thread is faster here


def images(n: int = 6, size: int = 96, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, size, size, 3), dtype=np.uint8)


@pytest.fixture(scope="module")
def dino() -> DinoV3Target:
    return DinoV3Target.from_config(DinoV3EncoderConfig())


def compose_world(*overrides: str):
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            return compose(config_name="pretrain", overrides=list(overrides))
    finally:
        GlobalHydra.instance().clear()


def test_dinov3_shapes_and_registers_dropped(dino):
    x = images()
    out = dino.encode(x)
    assert dino.kind == "features" and dino.tokens_per_frame == 17 and dino.dim == 128
    assert out.shape == (6, 17, 128) and out.dtype == torch.float32
    full = dino.features(x)  # [N, 1 + 4 registers + 16 patches, D]
    assert full.shape == (6, 21, 128)
    assert torch.equal(out[:, 0], full[:, 0]) and torch.equal(out[:, 1:], full[:, 5:])
    assert not torch.allclose(out[:, 1:5], full[:, 1:5])  # registers differ from the patches kept


def test_dinov3_is_deterministic_frozen_and_batch_independent(dino):
    x = images(5)
    a, b = dino.encode(x), dino.encode(x)
    assert torch.equal(a, b)
    small = DinoV3Target(dino.model, 64, batch_size=2)  # 3 forwards instead of 1
    assert torch.allclose(small.encode(x), a, atol=1e-5)
    assert not dino.model.training and not any(p.requires_grad for p in dino.model.parameters())
    assert not torch.allclose(a[0], a[1])  # different images, different features


def test_dinov3_fingerprint_follows_weights_and_config():
    a = DinoV3Target.from_config(DinoV3EncoderConfig())
    b = DinoV3Target.from_config(DinoV3EncoderConfig())
    assert a.fingerprint() == b.fingerprint()  # seeded init
    with torch.no_grad():
        b.model.embeddings.cls_token.add_(1e-3)
    b._fingerprint = None
    assert a.fingerprint() != b.fingerprint()
    c = DinoV3Target(a.model, image_size=32)
    assert c.fingerprint() != a.fingerprint() and c.tokens_per_frame == 5
    d = DinoV3Target.from_config(DinoV3EncoderConfig(layers=2))
    assert d.fingerprint() != a.fingerprint()


def test_real_weights_load_from_a_local_folder(tmp_path):
    # the path a user's /local/dinov3-vitl16 takes, with a small model saved the same way
    cfg = DINOv3ViTConfig(image_size=32, patch_size=16, hidden_size=64, intermediate_size=128,
                          num_hidden_layers=2, num_attention_heads=4, num_register_tokens=4)
    torch.manual_seed(1)
    model = DINOv3ViTModel(cfg).eval()
    model.save_pretrained(tmp_path / "dinov3-small")
    world = compose_world(f"world.encoder.pretrained={tmp_path / 'dinov3-small'}", "world.encoder.image_size=48",
                          f"paths.root={tmp_path}").world
    enc = build_target_encoder(world)
    assert isinstance(enc, DinoV3Target) and enc.source == str(tmp_path / "dinov3-small")
    assert enc.tokens_per_frame == 1 + 9 and enc.dim == 64  # 48 px / 16 = 3 x 3 patches
    x = images(3, 48)
    from deepsight.targets.base import IMAGENET_MEAN, IMAGENET_STD, to_pixels

    with torch.no_grad():
        ref = model(pixel_values=to_pixels(x, IMAGENET_MEAN, IMAGENET_STD)).last_hidden_state
    assert torch.allclose(enc.encode(x), torch.cat([ref[:, :1], ref[:, 5:]], 1), atol=1e-5)
    with pytest.raises(FileNotFoundError, match="config.json missing"):
        DinoV3Target.from_pretrained(tmp_path / "nowhere", 64)
    # the same weights read from another folder keep their fingerprint (and cached targets)
    import shutil

    shutil.copytree(tmp_path / "dinov3-small", tmp_path / "moved" / "dinov3-small")
    moved = DinoV3Target.from_pretrained(tmp_path / "moved" / "dinov3-small", 48)
    assert moved.fingerprint() == DinoV3Target.from_pretrained(tmp_path / "dinov3-small", 48).fingerprint()


def test_vqvae_codes_range_and_round_trip():
    torch.manual_seed(0)
    cfg = VQVAEConfig()
    model = VQVAE(cfg).train()
    x = images(8, 64)
    model(torch.from_numpy(x).permute(0, 3, 1, 2).float() / 255 - 0.5)  # data-dependent codebook init
    enc = VQVAETarget(model.eval())
    codes = enc.encode(x)
    assert enc.kind == "codes" and enc.tokens_per_frame == 64 and enc.codebook_size == 256
    assert codes.shape == (8, 64) and codes.dtype == torch.int64
    assert int(codes.min()) >= 0 and int(codes.max()) < 256
    assert torch.equal(codes, enc.encode(x))
    recon = enc.decode(codes)
    assert recon.shape == (8, 64, 64, 3) and recon.dtype == np.uint8
    # decoding goes through the codebook: the codes alone determine the image
    again = enc.decode(codes.clone())
    assert np.array_equal(recon, again)
    other = codes.clone()
    other[:, 0] = (other[:, 0] + 1) % 256
    assert not np.array_equal(enc.decode(other), recon)


def test_codebook_ema_pulls_codes_to_their_data_and_restarts_dead_ones():
    torch.manual_seed(0)
    cb = Codebook(4, 2, decay=0.5).train()
    data = torch.tensor([[5.0, 5.0], [5.1, 4.9], [-5.0, -5.0], [-4.9, -5.1]])
    z = data.view(1, 2, 2, 2).permute(0, 3, 1, 2)  # [B, C, h, w]
    for _ in range(20):
        cb(z)
    picked = cb.indices(data)
    assert torch.allclose(cb.embed[picked], data, atol=0.2)  # codes sit on their clusters
    dead = set(range(4)) - set(picked.tolist())
    assert dead  # 4 codes, 2 clusters: some unused
    moved = cb.restart_dead(torch.tensor([[100.0, 0.0]]))
    assert moved == len(dead)
    assert all(torch.equal(cb.embed[d], torch.tensor([100.0, 0.0])) for d in dead)
    assert cb.restart_dead(data) == 4  # nothing used since the last restart: all move


def test_vqvae_save_and_load_and_fingerprint(tmp_path):
    torch.manual_seed(0)
    enc = VQVAETarget(VQVAE(VQVAEConfig(codebook_size=64)))
    enc.save(tmp_path / "vq")
    back = VQVAETarget.load(tmp_path / "vq")
    assert back.cfg == enc.cfg and back.fingerprint() == enc.fingerprint()
    x = images(2, 64)
    assert torch.equal(back.encode(x), enc.encode(x))
    with torch.no_grad():
        back.model.codebook.embed.mul_(2)
    back._fingerprint = None
    assert back.fingerprint() != enc.fingerprint()
    with pytest.raises(FileNotFoundError, match="not a saved VQ-VAE"):
        VQVAETarget.load(tmp_path)


def test_world_none_has_no_encoder():
    assert build_target_encoder(compose_world("world=none").world) is None


def test_require_cached_fails_naming_the_command(tmp_path):
    from tests.synthetic_clips import write_clip

    write_clip(tmp_path / "clips", frames=25)
    world = compose_world(f"paths.root={tmp_path}", f"paths.clips={tmp_path / 'clips'}",
                          "world.encoder.require_cached=true").world
    with pytest.raises(FileNotFoundError, match=r"run `python -m deepsight.targets.pretrain world=dinov3`"):
        build_target_encoder(world)
    with pytest.raises(FileNotFoundError, match="world=vae"):
        build_target_encoder(compose_world(f"paths.root={tmp_path}", f"paths.clips={tmp_path / 'clips'}",
                                           "world=vae", "world.encoder.require_cached=true").world)


def test_no_clips_to_pretrain_on_names_the_folder(tmp_path):
    world = compose_world(f"paths.root={tmp_path}", f"paths.clips={tmp_path / 'empty'}").world
    with pytest.raises(FileNotFoundError, match=f"{tmp_path / 'empty'}: no clips.*deepsight.sim.collect"):
        build_target_encoder(world)


@pytest.mark.parametrize("name, enc_cls", [("dinov3", DinoV3EncoderConfig), ("vae", VQVAEConfig)])
def test_world_yaml_mirrors_the_dataclasses(tmp_path, name, enc_cls):
    cfg = compose_world(f"world={name}", f"paths.root={tmp_path}")
    spec = world_target_config(cfg.world)
    assert spec.name == name and spec.cache_dir == Path(cfg.paths.cache) / "targets"
    assert spec.view == ViewConfig()  # every view default is the yaml's
    expected = dataclasses.replace(enc_cls(), pretrain=dataclasses.replace(enc_cls().pretrain,
                                                                           clips=str(cfg.paths.clips)))
    assert spec.encoder == expected  # and every encoder / pretraining default


def test_world_config_errors_name_the_key(tmp_path):
    base = compose_world(f"paths.root={tmp_path}").world
    from omegaconf import OmegaConf

    d = OmegaConf.to_container(base, resolve=True)
    with pytest.raises(ConfigError, match=r"world.encoder: unknown key\(s\) \['layer'\]"):
        world_target_config({**d, "encoder": {**d["encoder"], "layer": 3}})
    with pytest.raises(ConfigError, match="world.mode='latent'"):
        world_target_config({**d, "mode": "latent"})
    with pytest.raises(ConfigError, match="world.encoder.kind='vqvae' does not fit world.mode='features'"):
        world_target_config({**d, "encoder": {**d["encoder"], "kind": "vqvae"}})
    with pytest.raises(ConfigError, match="world.frames=7"):
        world_target_config({**d, "frames": 7})
