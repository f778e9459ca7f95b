"""The frozen vision tower's outputs are computed once, cached per clip, and give the same
batch as recomputing them."""

from __future__ import annotations

import torch

from deepsight.data.clips import find_clips
from deepsight.data.samples import SampleBuilder, index_samples
from deepsight.data.vision_cache import VisionFeatureCache
from tests.conftest import one_thread
from tests.test_model_common import tiny_model

CAMS = ["rgb_front", "rgb_back"]


def test_cached_features_match_the_tower_and_are_reused(tmp_path, sim_clips, monkeypatch):
    clips = find_clips(sim_clips).clips
    keys = index_samples(clips, stride=10)
    with one_thread():
        model = tiny_model(tmp_path, world="none", cot=False)
        cache = VisionFeatureCache(model, CAMS, "rgb_front", tmp_path / "vision")
        first = cache.prepare(clips, keys, progress=False)
        assert first.clips_computed == len(clips) and first.images_encoded > 0

        calls = []
        real = model.encode_images
        monkeypatch.setattr(model, "encode_images", lambda *a: calls.append(1) or real(*a))
        again = VisionFeatureCache(model, CAMS, "rgb_front", tmp_path / "vision")
        assert again.prepare(clips, keys, progress=False).clips_computed == 0 and not calls

        # a sample's cached embeds equal the tower run on its images, in the processor's order
        k = keys[1]
        plain = SampleBuilder(clips, CAMS)(k)
        cached = SampleBuilder(clips, CAMS, vision=again)(k)
        assert "images" not in cached
        proc = model.make_processor()
        batch = proc([plain])
        with torch.no_grad():
            direct = real(batch.pixel_values, batch.image_grid_thw)
        assert cached["image_embeds"].shape == direct.shape
        assert torch.allclose(cached["image_embeds"], direct, atol=2e-3)  # fp16 storage
        out_plain = model(batch)
        out_cached = model(proc([cached]))
        assert torch.allclose(out_plain.loss, out_cached.loss, atol=1e-3)


def test_a_different_tower_gets_its_own_cache(tmp_path):
    with one_thread():
        a = VisionFeatureCache(tiny_model(tmp_path, world="none", cot=False), CAMS, "rgb_front", tmp_path / "v")
        b = VisionFeatureCache(tiny_model(tmp_path, world="none", cot=False, vision_seed=7), CAMS, "rgb_front",
                               tmp_path / "v")
    assert a.store.dir != b.store.dir


def test_a_clip_entry_grows_instead_of_being_replaced(tmp_path, sim_clips, monkeypatch):
    clips = find_clips(sim_clips).clips[:1]
    keys = index_samples(clips, stride=10)
    with one_thread():
        model = tiny_model(tmp_path, world="none", cot=False)
        cache = VisionFeatureCache(model, CAMS, "rgb_front", tmp_path / "vision")
        first = cache.prepare(clips, keys[:1], progress=False)
        # a later prepare of other frames encodes only those and keeps the first ones
        more = VisionFeatureCache(model, CAMS, "rgb_front", tmp_path / "vision").prepare(clips, keys, progress=False)
        assert 0 < more.images_encoded < first.images_encoded * len(keys)
        calls = []
        real = model.encode_images
        monkeypatch.setattr(model, "encode_images", lambda *a: calls.append(1) or real(*a))
        for subset in (keys[:1], keys[1:], keys):  # every subset is served from the one entry
            again = VisionFeatureCache(model, CAMS, "rgb_front", tmp_path / "vision")
            assert again.prepare(clips, subset, progress=False).clips_computed == 0
        assert not calls and len(list((tmp_path / "vision").rglob("*.pt"))) == 1
        # another camera order is another entry, not a misread one
        other = VisionFeatureCache(model, CAMS[::-1], "rgb_front", tmp_path / "vision")
        assert other.prepare(clips, keys[:1], progress=False).clips_computed == 1
