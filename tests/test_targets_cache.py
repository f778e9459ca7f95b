"""The feature cache: computed once, keyed by everything that changes targets, per clip."""

from __future__ import annotations

import os
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from deepsight.bench.targets import CountingEncoder, run, world_config
from deepsight.data.clips import open_clip
from deepsight.targets.base import stable_hash
from deepsight.targets.cache import CacheError, TensorStore, WorldTargets, clip_fingerprint
from deepsight.targets.dinov3 import DinoV3EncoderConfig, DinoV3Target
from deepsight.targets.views import TargetViews, ViewConfig, ViewError
from deepsight.targets.vqvae import VQVAE, VQVAEConfig, VQVAETarget
from tests.synthetic_clips import write_clip

pytestmark = pytest.mark.usefixtures("single_thread")  # tiny tensors: one thread is faster here


@pytest.fixture(scope="module")
def clips(tmp_path_factory) -> list[Path]:
    root = tmp_path_factory.mktemp("clips")
    return [write_clip(root, route=r, frames=30, seed=r) for r in range(2)]


@pytest.fixture(scope="module")
def dino() -> DinoV3Target:
    return DinoV3Target.from_config(DinoV3EncoderConfig(layers=2))


def index_of(clips: list[Path], frames=range(0, 10, 2)) -> list[tuple[Path, int]]:
    return [(c, t) for c in clips for t in frames]


def test_targets_match_the_encoder_and_a_second_epoch_never_encodes(tmp_path, clips, dino):
    enc = CountingEncoder(dino)
    view = ViewConfig(frames=5)
    wt = WorldTargets(enc, view, tmp_path)
    stats = wt.prepare(index_of(clips), progress=False)
    assert stats.samples == 10 and stats.samples_computed == 10 and stats.clips_computed == 2
    assert enc.images == 10 * 5 and stats.images_encoded == 50
    x = wt.get(clips[0], 4)
    assert x.shape == (5, 17, 128) and x.dtype == torch.float32
    direct = dino.encode(TargetViews(view).load(open_clip(clips[0]), 4))  # [F, T, D]
    assert torch.allclose(x, direct, atol=2e-2, rtol=1e-2)  # fp16 storage
    calls = enc.calls
    for _ in range(2):  # two more epochs, one object
        wt.prepare(index_of(clips), progress=False)
        for c, t in index_of(clips):
            wt.get(c, t)
    again = WorldTargets(enc, view, tmp_path)  # a new run
    s2 = again.prepare(index_of(clips), progress=False)
    assert torch.equal(again.get(clips[0], 4), x)
    assert enc.calls == calls and s2.samples_computed == 0


def test_key_changes_with_encoder_view_frames_source_and_warp(tmp_path, dino):
    base = WorldTargets(dino, ViewConfig(), tmp_path).key
    assert WorldTargets(dino, ViewConfig(), tmp_path).key == base
    other = DinoV3Target.from_config(DinoV3EncoderConfig(layers=2))
    with torch.no_grad():
        other.model.norm.weight.mul_(1.01)
    variants = [
        WorldTargets(other, ViewConfig(), tmp_path),
        WorldTargets(dino, ViewConfig(view="front"), tmp_path),
        WorldTargets(dino, ViewConfig(frames=1), tmp_path),
        WorldTargets(dino, ViewConfig(source="bev_semantic"), tmp_path),
        WorldTargets(dino, ViewConfig(fill=(255, 0, 0)), tmp_path),
        WorldTargets(dino, ViewConfig(theta_offset=0.1), tmp_path),
    ]
    keys = [v.key for v in variants]
    assert base not in keys and len(set(keys)) == len(keys)


def test_only_new_or_changed_clips_and_missing_frames_are_computed(tmp_path, tmp_path_factory, dino):
    root = tmp_path_factory.mktemp("grow")
    a = write_clip(root, route=0, frames=30, seed=0)
    enc = CountingEncoder(dino)
    wt = WorldTargets(enc, ViewConfig(frames=1), tmp_path)
    wt.prepare(index_of([a]), progress=False)
    assert enc.images == 5
    first = wt.get(a, 4)
    b = write_clip(root, route=1, frames=30, seed=1)
    s = WorldTargets(enc, ViewConfig(frames=1), tmp_path).prepare(index_of([a, b]), progress=False)
    assert s.clips_computed == 1 and enc.images == 10  # only clip b
    s = wt.prepare(index_of([a, b], range(0, 12)), progress=False)  # a superset of frames
    assert s.samples_computed == 14 and enc.images == 24  # 7 new frames per clip, old rows kept
    assert torch.equal(wt.get(a, 4), first)
    assert torch.allclose(wt.get(a, 11), dino.encode(TargetViews(wt.view).load(open_clip(a), 11)), atol=2e-2)
    anno = a / "anno" / "00003.json.gz"
    st = anno.stat()
    os.utime(anno, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # the clip was rewritten
    s = wt.prepare(index_of([a, b], range(0, 12)), progress=False)
    assert s.clips_computed == 1 and s.samples_computed == 12  # clip a again, b from disk
    files = sorted(p.name for p in wt.store.dir.rglob("*.pt"))
    assert len(files) == 2, files  # the stale version of clip a is gone


def test_prepare_rejects_a_frame_without_future_before_encoding(tmp_path, clips, dino):
    enc = CountingEncoder(dino)
    wt = WorldTargets(enc, ViewConfig(frames=5), tmp_path)
    with pytest.raises(ViewError, match=f"{clips[1].name}: no world target at frame 10"):
        wt.prepare([(clips[0], 0), (clips[1], 10)], progress=False)
    with pytest.raises(KeyError, match="were not prepared"):
        wt.get(clips[0], 0)


def test_corrupt_cache_file_is_an_error_naming_it_and_the_fix(tmp_path, clips, dino):
    wt = WorldTargets(dino, ViewConfig(frames=1), tmp_path)
    wt.prepare(index_of(clips[:1]), progress=False)
    (f,) = list(wt.store.dir.rglob("*.pt"))
    f.write_bytes(b"not a tensor file")
    with pytest.raises(CacheError, match=rf"{f}: corrupt cache file.*rm '{f}' and rerun"):
        WorldTargets(dino, ViewConfig(frames=1), tmp_path).prepare(index_of(clips[:1]), progress=False)
    f.unlink()  # the documented fix: only this clip is recomputed
    enc = CountingEncoder(dino)
    WorldTargets(enc, ViewConfig(frames=1), tmp_path).prepare(index_of(clips[:1]), progress=False)
    assert enc.images == 5


def test_codes_are_stored_as_int16_and_returned_as_long(tmp_path, clips):
    torch.manual_seed(0)
    vq = VQVAETarget(VQVAE(VQVAEConfig()))
    wt = WorldTargets(vq, ViewConfig(frames=5, source="bev_semantic"), tmp_path)
    wt.prepare(index_of(clips), progress=False)
    x = wt.get(clips[1], 2)
    assert x.shape == (5, 64) and x.dtype == torch.int64
    assert torch.equal(x, vq.encode(TargetViews(wt.view).load(open_clip(clips[1]), 2)))
    (f,) = list(wt.store.dir.rglob(f"{clips[1].name}-*.pt"))
    assert torch.load(f, weights_only=True)["targets"].dtype == torch.int16


def test_front_view_encodes_each_frame_once(tmp_path, clips, dino):
    enc = CountingEncoder(dino)
    wt = WorldTargets(enc, ViewConfig(view="front"), tmp_path)
    s = wt.prepare([(clips[0], t) for t in range(10)], progress=False)
    # frames 0..29 cover every t + {0, 5, .., 20}, t < 10: shared across samples, no warp
    assert s.images_encoded == enc.images == 30
    assert torch.equal(wt.get(clips[0], 0)[1], wt.get(clips[0], 5)[0])


def test_workers_get_a_copy_without_the_encoder(tmp_path, clips, dino):
    wt = WorldTargets(dino, ViewConfig(frames=1), tmp_path)
    wt.prepare(index_of(clips), progress=False)
    want = wt.get(clips[0], 2)
    worker = pickle.loads(pickle.dumps(wt))
    assert worker.encoder is None
    assert torch.equal(worker.get(clips[0], 2), want)
    assert torch.equal(worker.get(open_clip(clips[0]), 2), want)  # the data module passes Clip objects


def test_tensor_store_is_atomic_and_keyed(tmp_path):
    store = TensorStore(tmp_path, {"what": "vision tower", "size": 224}, prefix="vlm")
    assert store.dir.name == f"vlm-{stable_hash({'size': 224, 'what': 'vision tower'})}"
    assert store.load("ds/clip", "f1") is None
    store.save("ds/clip", "f1", {"x": torch.arange(3)})
    assert torch.equal(store.load("ds/clip", "f1")["x"], torch.arange(3))
    store.save("ds/clip", "f2", {"x": torch.arange(4)})
    assert store.load("ds/clip", "f1") is None  # stale version removed
    store.save("ds/clip-b", "f1", {"x": torch.ones(1)})
    assert store.load("ds/clip", "f2") is not None  # a name that extends another is not stale
    assert not [p for p in store.dir.rglob("*") if p.name.endswith(".tmp")]
    assert (store.dir / "manifest.json").is_file()


def test_clip_fingerprint_follows_frames_and_files(tmp_path):
    c = write_clip(tmp_path, frames=22, seed=0)
    fp = clip_fingerprint(c, ("anno", "camera/rgb_top_down"))
    assert fp == clip_fingerprint(c, ("anno", "camera/rgb_top_down"))
    img = c / "camera" / "rgb_top_down" / "00004.jpg"
    img.write_bytes(img.read_bytes() + b"\0")
    assert clip_fingerprint(c, ("anno", "camera/rgb_top_down")) != fp
    fp2 = clip_fingerprint(c, ("anno",))
    shutil.copy(c / "anno" / "00021.json.gz", c / "anno" / "00022.json.gz")
    assert clip_fingerprint(c, ("anno",)) != fp2


def test_benchmark_warm_pass_never_encodes(tmp_path):
    write_clip(tmp_path / "clips", frames=30)  # (the benchmark's default collects embedded-world clips)
    res = run(world_config(["world=vae", "world.frames=1", f"paths.root={tmp_path}"]), samples=20,
              clips_dir=tmp_path / "clips", workdir=tmp_path)
    assert res.samples == 20 and res.cold.encode_calls > 0 and res.cold.images_encoded == 20
    assert res.warm.encode_calls == 0 and res.ratio > 1
    assert "cold / warm" in str(res)
    assert np.isfinite(res.ratio)
