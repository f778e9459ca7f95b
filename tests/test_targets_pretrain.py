"""Pretraining the embedded target encoders: the losses fall, the result is cached once and
reused, its key follows data and config, and the CLI reports what it reached."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from deepsight.data.clips import find_clips
from deepsight.targets import build_target_encoder, pretrain, world_target_config
from deepsight.targets.dinov3 import DinoPretrainConfig, DinoV3EncoderConfig, DinoV3Target
from deepsight.targets.pretrain import (
    _vehicle_cells,
    accuracies,
    encoder_dir,
    knn_predict,
    load_renders,
    split_holdout,
    train_dino,
    train_vqvae,
)
from deepsight.targets.pretrain_modules import colour_jitter, random_crops
from deepsight.targets.views import ViewConfig
from deepsight.targets.vqvae import VQPretrainConfig, VQVAEConfig, VQVAETarget
from tests.synthetic_clips import write_clip

CONF = Path(__file__).resolve().parents[1] / "conf"
TINY_DINO = ["world.encoder.image_size=32", "world.encoder.hidden_size=32", "world.encoder.layers=2",
             "world.encoder.heads=2", "world.encoder.registers=2", "world.encoder.pretrain.steps=6",
             "world.encoder.pretrain.batch=4", "world.encoder.pretrain.out_dim=32",
             "world.encoder.pretrain.head_hidden=32", "world.encoder.pretrain.bottleneck=16",
             "world.encoder.pretrain.local_crops=2", "world.encoder.pretrain.local_size=16",
             "world.encoder.pretrain.warmup_steps=2", "world.encoder.pretrain.max_images=60"]
TINY_VQ = ["world=vae", "world.encoder.image_size=32", "world.encoder.downsamples=2", "world.encoder.channels=16",
           "world.encoder.codebook_size=32", "world.encoder.pretrain.steps=6", "world.encoder.pretrain.batch=4",
           "world.encoder.pretrain.max_images=60", "world.encoder.pretrain.restart_every=3"]


pytestmark = pytest.mark.usefixtures("single_thread")  # tiny tensors: one thread is faster here


@pytest.fixture(scope="module")
def clip_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("pretrain_clips")
    for r in range(3):
        write_clip(root, route=r, frames=30, seed=r)
    return root


@pytest.fixture(scope="module")
def renders(clip_root):
    return load_renders(find_clips(clip_root).clips, ViewConfig(), max_images=90, size=64)


def world(tmp_path: Path, clip_root: Path, *overrides: str):
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            return compose(config_name="pretrain", overrides=[f"paths.root={tmp_path}", f"paths.clips={clip_root}",
                                                              *overrides])
    finally:
        GlobalHydra.instance().clear()


def test_dino_loss_falls_in_a_handful_of_steps(renders):
    p = DinoPretrainConfig(steps=40, batch=8, lr=1e-3, warmup_steps=5, out_dim=64, head_hidden=64, bottleneck=32,
                           local_crops=2, local_size=16, freeze_last_layer_steps=0)
    cfg = DinoV3EncoderConfig(image_size=32, hidden_size=32, layers=2, heads=2, registers=2, pretrain=p)
    teacher, hist = train_dino(cfg, renders.images, progress=False)
    loss = [h["loss"] for h in hist]
    assert len(hist) == 40 and all(math.isfinite(v) for v in loss)
    assert np.mean(loss[-5:]) < np.mean(loss[:5]) - 0.3, (loss[:5], loss[-5:])
    assert hist[-1]["teacher_entropy"] < math.log(64) - 0.2  # sharpened, not collapsed to uniform
    assert hist[-1]["momentum"] == pytest.approx(1.0, abs=1e-3) and hist[0]["momentum"] == pytest.approx(0.99)
    init = DinoV3Target.from_config(cfg).model
    assert not torch.allclose(teacher.embeddings.cls_token, init.embeddings.cls_token)  # the EMA moved


def test_vqvae_reconstruction_falls_and_codes_stay_in_use(renders):
    cfg = VQVAEConfig(image_size=32, downsamples=2, channels=16, codebook_size=32,
                      pretrain=VQPretrainConfig(steps=60, batch=16, lr=2e-3, warmup_steps=5, restart_every=10))
    model, hist = train_vqvae(cfg, renders.images, progress=False)
    rec = [h["rec"] for h in hist]
    assert np.mean(rec[-5:]) < 0.6 * np.mean(rec[:5]), (rec[:5], rec[-5:])
    assert hist[-1]["codes_in_batch"] >= 4 and hist[-1]["restarted"] > 0
    enc = VQVAETarget(model)
    codes = enc.encode(renders.images[:4])
    assert codes.shape == (4, 64) and int(codes.max()) < 32


def test_augmentations_keep_shape_and_range():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(3, 3, 64, 64, generator=g)
    crops = random_crops(x, 32, (0.1, 0.4), 15.0, g)
    assert crops.shape == (3, 3, 32, 32)
    j = colour_jitter(x, g)
    assert j.shape == x.shape and float(j.min()) >= 0 and float(j.max()) <= 1 and not torch.equal(j, x)
    ramp = torch.linspace(0, 1, 64).expand(3, 3, 64, 64).contiguous()  # brightness = column
    same = random_crops(ramp, 64, (1.0, 1.0), 0.0, torch.Generator().manual_seed(0))
    # a full-area crop without rotation keeps the centre and the left-to-right order
    assert torch.allclose(same[:, :, :, 31:33].mean(), torch.tensor(0.5), atol=0.02)
    assert (same[:, :, 32, 1:] >= same[:, :, 32, :-1] - 1e-6).all()


def test_probe_labels_and_knn(renders, clip_root):
    assert set(renders.labels) == {"vehicles_in_view", "road_bend"}
    bend = renders.labels["road_bend"]
    frames = np.concatenate([np.arange(30)] * 3)
    assert (bend[frames >= 10] == -1).all() and (bend[frames < 10] >= 0).all()  # needs 2 s of future
    quiet = load_renders(find_clips(clip_root).clips[:1], ViewConfig(), 30, 64)
    assert set(np.unique(quiet.labels["vehicles_in_view"])) <= {0, 1, 2, 3}
    train, test, how = split_holdout(renders, 0.34)
    assert "1 of 3 clips" in how and len(np.unique(renders.clip[test])) == 1
    assert not set(renders.clip[test]) & set(renders.clip[train])
    ids = np.zeros((128, 128), np.uint8)
    ids[40:44, 100:104] = 5  # a vehicle in row 1, column 3 of a 4 x 4 patch grid
    assert _vehicle_cells(ids, 4).tolist() == [0] * 7 + [1] + [0] * 8
    with_cells = load_renders(find_clips(clip_root).clips[:1], ViewConfig(), 10, 64, grid=4)
    assert with_cells.vehicle_cells.shape == (10, 16)
    assert load_renders(find_clips(clip_root).clips[:1], ViewConfig(view="front"), 10, 64, grid=4).vehicle_cells is None
    a = torch.tensor([[1.0, 0.0]] * 10 + [[0.0, 1.0]] * 10)
    y = np.array([0] * 10 + [1] * 10)
    assert knn_predict(a, y, torch.tensor([[0.9, 0.1], [0.2, 0.8]]), k=5).tolist() == [0, 1]
    assert accuracies(np.array([0, 0, 0, 1]), np.array([0, 0, 1, 1])) == (0.75, 0.75)
    assert accuracies(np.array([0, 0, 0, 0]), np.array([0, 0, 0, 1])) == (0.75, 0.5)


def test_encoder_is_pretrained_once_then_reused(tmp_path, clip_root, caplog, monkeypatch):
    cfg = world(tmp_path, clip_root, *TINY_DINO)
    with caplog.at_level(logging.INFO, logger="deepsight.targets.pretrain"):
        enc = build_target_encoder(cfg.world, progress=False)
    assert "pretraining it now" in caplog.text and "python -m deepsight.targets.pretrain world=dinov3" in caplog.text
    assert enc.tokens_per_frame == 5 and enc.dim == 32
    out = encoder_dir(world_target_config(cfg.world), find_clips(clip_root).clips)
    report = json.loads((out / "report.json").read_text())
    assert len(report["history"]) == 6 and report["loss_curve"] and report["clips"] == 3
    assert set(report["probe"]["tasks"]) == {"vehicles_in_view", "road_bend"}
    assert set(report["probe"]["patch_tasks"]) == {"vehicle_in_patch"}  # the clips have bev_semantic

    def no_training(*a, **k):
        raise AssertionError("pretrained again although cached")

    monkeypatch.setattr(pretrain, "train_dino", no_training)
    again = build_target_encoder(cfg.world, progress=False)
    assert again.fingerprint() == enc.fingerprint()
    cfg2 = world(tmp_path, clip_root, *TINY_DINO, "world.encoder.require_cached=true")
    assert build_target_encoder(cfg2.world).fingerprint() == enc.fingerprint()  # cached: no error


def test_encoder_key_follows_data_and_config(tmp_path, tmp_path_factory):
    root = tmp_path_factory.mktemp("keyclips")
    write_clip(root, route=0, frames=25, seed=0)
    spec = world_target_config(world(tmp_path, root, *TINY_DINO).world)
    key = encoder_dir(spec, find_clips(root).clips)
    assert encoder_dir(world_target_config(world(tmp_path, root, *TINY_DINO, "world.encoder.batch_size=7").world),
                       find_clips(root).clips) == key  # encode batching does not change weights
    assert encoder_dir(world_target_config(world(tmp_path, root, *TINY_DINO, "world.encoder.pretrain.steps=7").world),
                       find_clips(root).clips) != key
    assert encoder_dir(world_target_config(world(tmp_path, root, *TINY_DINO, "world.source=bev_semantic").world),
                       find_clips(root).clips) != key
    write_clip(root, route=1, frames=25, seed=1)
    assert encoder_dir(spec, find_clips(root).clips) != key


def test_cli_pretrains_the_vqvae_and_reports(tmp_path, clip_root, capsys):
    cfg = world(tmp_path, clip_root, *TINY_VQ)
    pretrain.main(cfg)
    out = capsys.readouterr().out
    assert "vqvae: 60 images from 3 clips" in out and "held-out MSE" in out and "codes used" in out
    enc_dir = Path(out.splitlines()[0])
    report = json.loads((enc_dir / "report.json").read_text())
    assert 0 < report["eval"]["mse"] < 1 and 1 <= report["eval"]["codes_used"] <= 32
    loaded = build_target_encoder(cfg.world)
    assert isinstance(loaded, VQVAETarget) and loaded.tokens_per_frame == 64
    with pytest.raises(SystemExit, match="world=none"):
        pretrain.main(world(tmp_path, clip_root, "world=none"))


@pytest.mark.slow
def test_default_dino_features_beat_chance_on_held_out_clips(tmp_path, capsys):
    # the embedded default architecture, half the default steps (about 2 minutes on 1 core)
    root = tmp_path / "clips"
    for r in range(8):
        write_clip(root, route=r, frames=100, seed=100 + r)
    pretrain.main(world(tmp_path, root, "world.encoder.pretrain.steps=300"))
    out = capsys.readouterr().out
    report = json.loads((Path(out.splitlines()[0]) / "report.json").read_text())
    curve = [loss for _, loss in report["loss_curve"]]
    assert curve[-1] < curve[0] - 1.0
    bend = report["probe"]["tasks"]["road_bend"]
    assert bend["trained_knn"][1] > bend["chance_balanced"] + 0.15


def test_pretraining_matches_the_golden_fingerprints(renders):
    """The DINO and VQ-VAE pretraining steps give the figures recorded (tests/golden/
    pretrain.json) with the plain loops they were before they became LightningModules."""
    from tests.test_golden import match_golden

    p = DinoPretrainConfig(steps=8, batch=8, lr=1e-3, warmup_steps=2, out_dim=64, head_hidden=64, bottleneck=32,
                           local_crops=2, local_size=16, freeze_last_layer_steps=2)
    cfg = DinoV3EncoderConfig(image_size=32, hidden_size=32, layers=2, heads=2, registers=2, pretrain=p)
    teacher, hist = train_dino(cfg, renders.images, progress=False)
    got = {f"loss_{h['step']}": h["loss"] for h in hist}
    got["teacher_abs_sum"] = float(sum(q.double().abs().sum() for q in teacher.parameters()))
    # 1e-4: a last-bit difference between CPUs grows over the eight DINO steps (1.6e-5 at step 7 measured)
    match_golden("pretrain", "dino", got, rel=1e-4)
    vq = VQVAEConfig(image_size=32, downsamples=2, channels=16, codebook_size=32,
                     pretrain=VQPretrainConfig(steps=12, batch=16, lr=2e-3, warmup_steps=3, restart_every=4))
    model, hist = train_vqvae(vq, renders.images, progress=False)
    got = {f"loss_{h['step']}": h["loss"] for h in hist}
    got |= {"restarted": float(hist[-1]["restarted"]),
            "abs_sum": float(sum(q.detach().double().abs().sum() for q in model.parameters()))}
    match_golden("pretrain", "vqvae", got)
