"""The processor: samples -> token sequences, labels, patches, world targets; errors name the key."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from deepsight.config import ConfigError
from deepsight.model.processor import (
    IGNORE,
    KIND_CODE,
    KIND_COT,
    KIND_TRAJ,
    DeepSightProcessor,
    SampleError,
    patchify,
)
from deepsight.model.text import ego_text
from deepsight.model.tokenizer import build_tokenizer
from tests.test_model_common import CAMS, HIST, SIZE, make_sample, tiny_cfg

PER_IMAGE = (SIZE // 28) ** 2  # 4 merged tokens per 56 x 56 image


def processor(tmp_path, **kw) -> DeepSightProcessor:
    cfg = tiny_cfg(tmp_path, **kw)
    return DeepSightProcessor(cfg, build_tokenizer(cfg))


def row(batch, b: int, key: str = "input_ids") -> list[int]:
    """Row b of a batch field without its left padding."""
    n = int(batch.attention_mask[b].sum())
    return getattr(batch, key)[b, -n:].tolist()


def test_patchify_matches_transformers_qwen2vl_image_processor():
    from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import Qwen2VLImageProcessorPil

    img = np.random.default_rng(0).integers(0, 256, (56, 84, 3), dtype=np.uint8)
    ref = Qwen2VLImageProcessorPil(do_resize=False)(images=[img], return_tensors="pt")
    x = torch.tensor(img).permute(2, 0, 1).float() / 255
    x = (x - torch.tensor([0.48145466, 0.4578275, 0.40821073]).view(3, 1, 1)) / \
        torch.tensor([0.26862954, 0.26130258, 0.27577711]).view(3, 1, 1)
    ours = patchify(x)
    assert ref["image_grid_thw"].tolist() == [[1, 4, 6]]
    assert ours.shape == ref["pixel_values"].shape == (24, 1176)
    assert torch.allclose(ours, ref["pixel_values"].float(), atol=1e-5)


def test_batch_layout_labels_and_targets(tmp_path):
    proc = processor(tmp_path, world="features")
    ids = proc.ids
    samples = [make_sample(i, proc.cfg) for i in range(3)]  # 0, 2: cot None; 1: hard text
    b = proc(samples)
    B, L = b.input_ids.shape
    assert B == 3 and b.attention_mask.shape == (3, L) and b.labels.shape == (3, L)
    assert b.attention_mask[:, -1].all() and not b.attention_mask[0, 0]  # left padding
    n_img = CAMS + HIST
    assert b.image_grid_thw.tolist() == [[1, 4, 4]] * (3 * n_img)
    assert b.pixel_values.shape == (3 * n_img * 16, 1176) and b.vision_tokens == [n_img * PER_IMAGE] * 3
    assert (b.mm_token_type_ids == 1).sum(1).tolist() == [n_img * PER_IMAGE] * 3
    assert (b.mm_token_type_ids == 1).equal(b.input_ids == ids.image_pad)
    assert b.query_mask.sum(1).tolist() == [6, 6, 6]  # F * T = 2 * 3
    assert b.world_target.shape == (3, 2, 3, 8) and b.waypoints.shape == (3, 4, 2)
    for i, s in enumerate(samples):
        toks, labels, kind = row(b, i), row(b, i, "labels"), row(b, i, "label_kind")
        acts = proc.actions.encode(s["waypoints"]).ids
        assert toks[-6:] == [ids.traj_start, *acts, ids.traj_end]
        assert [t for t, k in zip(labels, kind, strict=True) if k == KIND_TRAJ] == acts + [ids.traj_end]
        cot = [t for t, k in zip(labels, kind, strict=True) if k == KIND_COT]
        if s["cot"] is None:
            assert cot == [ids.cot_none]
        else:
            assert cot[0] == ids.think_start and cot[-1] == ids.think_end
            assert proc.tok.decode(cot[1:-1]) == s["cot"]
        # only CoT and trajectory tokens are targets, and every target is labelled with itself
        assert all((lab == IGNORE) == (k == 0) for lab, k in zip(labels, kind, strict=True))
        assert all(lab in (IGNORE, t) for lab, t in zip(labels, toks, strict=True))
        # the prompt ends right after the world block: generation starts with the CoT span
        p = int(b.prompt_lengths[i])
        assert toks[p - 1] == ids.world_end and toks[p] in (ids.think_start, ids.cot_none)
        assert toks.index(ids.world_query) > max(j for j, t in enumerate(toks) if t == ids.image_pad)


def test_ego_text_precision_and_command():
    t = ego_text(5.234, [0.04, -0.26], [12.36, -0.01], 4, decimals=1)
    assert t == " speed +05.2 m/s, acceleration +00.0 -00.3, target +12.4 +00.0, command follow lane."
    assert "speed +05.23 m/s" in ego_text(5.234, [0, 0], [0, 0], 1, decimals=2)
    assert "speed +01.3 m/s" in ego_text(1.27, [0, 0], [0, 0], 1) and "target +99.9 -99.9" in ego_text(0, [0, 0], [140, -120], 1)
    with pytest.raises(ValueError, match="unknown RoadOption id 9"):
        ego_text(1.0, [0, 0], [0, 0], 9)


def test_ego_text_reaches_the_sequence(tmp_path):
    proc = processor(tmp_path, world="none")
    s = make_sample(0, proc.cfg)
    s.update(speed=5.234, acceleration=[0.0, 1.0], target_point=[20.0, -2.5], command=1)
    text = proc.tok.decode(row(proc([s]), 0))
    assert "speed +05.2 m/s, acceleration +00.0 +01.0, target +20.0 -02.5, command turn left." in text


def test_ego_motion_off_hides_speed_and_acceleration_from_text_and_vector(tmp_path):
    proc = processor(tmp_path, world="none", ego_motion=False)
    s = make_sample(0, proc.cfg)
    s.update(speed=5.234, acceleration=[0.0, 1.0], target_point=[20.0, -2.5], command=1)
    batch = proc([s])
    text = proc.tok.decode(row(batch, 0))
    assert " target +20.0 -02.5, command turn left." in text and "speed" not in text and "acceleration" not in text
    fast = proc([{**s, "speed": 9.0, "acceleration": [3.0, -2.0]}])  # another motion: the same input
    assert torch.equal(fast.input_ids, batch.input_ids) and torch.equal(fast.ego, batch.ego)
    assert batch.ego[0, :3].abs().sum() == 0 and batch.ego[0, 3:5].tolist() == pytest.approx([1.0, -0.125])
    with pytest.raises(ValueError, match="both or neither"):
        ego_text(None, [0, 0], [0, 0], 1)


def test_ego_motion_off_refuses_past_waypoints(tmp_path):
    with pytest.raises(ConfigError, match="ego_past_waypoints=true shows the ego's motion"):
        processor(tmp_path, ego_motion=False, ego_past_waypoints=True)


def test_token_budget_by_component(tmp_path):
    proc = processor(tmp_path, world="features")
    s = make_sample(1, proc.cfg)  # with a CoT text
    budget = proc.token_budget(s)
    n_cot = len(proc.tok(s["cot"], add_special_tokens=False)["input_ids"])
    assert budget["vision"] == (CAMS + HIST) * (PER_IMAGE + 2)
    assert budget["world"] == 6 + 2 and budget["cot"] == n_cot + 2 and budget["trajectory"] == 4 + 2
    assert budget["total"] == sum(v for k, v in budget.items() if k != "total") == len(row(proc([s]), 0))
    assert budget["text"] > 20  # prompt + ego text
    codes = processor(tmp_path, world="codes").token_budget(make_sample(0, tiny_cfg(tmp_path, world="codes")))
    assert codes["world"] == 6 + 2 and codes["cot"] == 1
    off = processor(tmp_path, world="none", cot=False).token_budget(s)
    assert off["world"] == 0 and off["cot"] == 0 and off["trajectory"] == 6


def test_cot_off_has_no_cot_span_and_needs_no_cot_key(tmp_path):
    proc = processor(tmp_path, world="none", cot=False)
    s = make_sample(1, proc.cfg)
    del s["cot"]
    b = proc([s])
    toks = row(b, 0)
    assert not {proc.ids.think_start, proc.ids.think_end, proc.ids.cot_none} & set(toks)
    assert (b.label_kind == KIND_COT).sum() == 0 and b.world_target is None and not b.query_mask.any()
    assert toks[int(b.prompt_lengths[0]) - 1] == proc.ids.traj_start  # generation starts at the actions


def test_codes_mode_teacher_forces_the_codes(tmp_path):
    proc = processor(tmp_path, world="codes")
    s = make_sample(0, proc.cfg)
    b = proc([s])
    toks, kind = row(b, 0), row(b, 0, "label_kind")
    codes = [t - proc.ids.code_first for t, k in zip(toks, kind, strict=True) if k == KIND_CODE]
    assert codes == s["world_target"].reshape(-1).tolist()
    p = int(b.prompt_lengths[0])
    assert toks[p - 1] == proc.ids.code_start and toks[p + 6] == proc.ids.code_end
    assert b.world_target.dtype == torch.long and b.world_target.shape == (1, 2, 3)


def test_generation_batches_stop_at_the_prompt(tmp_path):
    proc = processor(tmp_path, world="features")
    samples = [make_sample(i, proc.cfg) for i in range(2)]
    for s in samples:
        del s["waypoints"], s["world_target"], s["cot"]  # what a closed-loop agent has
    b = proc(samples, targets=False)
    assert b.labels is None and b.waypoints is None and b.world_target is None
    assert b.attention_mask.sum(1).tolist() == b.prompt_lengths.tolist()
    assert all(row(b, i)[-1] == proc.ids.world_end for i in range(2))


def test_counts_clipped_waypoints_and_truncated_cot(tmp_path):
    proc = processor(tmp_path, world="none")
    s = make_sample(1, proc.cfg, cot="Hard. " + "red light ahead, " * 20 + "stop.")
    s["waypoints"][3] = [40.0, 0.0]  # beyond x_max = 28
    b = proc([s, make_sample(2, proc.cfg)])
    assert b.clipped_waypoints == 1 and b.cot_truncated == 1
    assert (b.label_kind[0] == KIND_COT).sum() == proc.cfg.model.max_cot_tokens + 2


def test_images_are_resized_to_the_configured_size(tmp_path):
    proc = processor(tmp_path, world="none")
    s = make_sample(0, proc.cfg)
    s["images"] = np.full((CAMS, 84, 140, 3), 200, dtype=np.uint8)  # 84 x 140 camera frames
    s["history"] = np.full((4, 90, 160, 3), 10, dtype=np.uint8)
    b = proc([s])
    assert b.pixel_values.shape == ((CAMS + HIST) * 16, 1176)
    first = b.pixel_values[:16].view(16, 3, 2, 14, 14)
    want = (200 / 255 - 0.48145466) / 0.26862954
    assert torch.allclose(first[:, 0], torch.full_like(first[:, 0], want), atol=1e-4)


def test_cached_image_embeds_replace_pixels(tmp_path):
    proc = processor(tmp_path, world="none")
    samples = [make_sample(i, proc.cfg) for i in range(2)]
    n = (CAMS + HIST) * PER_IMAGE
    for i, s in enumerate(samples):
        s["image_embeds"] = torch.full((n, 64), float(i))
        del s["images"], s["history"]
    b = proc(samples)
    assert b.pixel_values is None and b.image_embeds.shape == (2 * n, 64)
    assert b.image_embeds[n:].eq(1).all()
    assert (b.input_ids == proc.ids.image_pad).sum() == 2 * n
    mixed = [make_sample(0, proc.cfg), samples[1]]
    with pytest.raises(SampleError, match="cache all or none"):
        proc(mixed)


@pytest.mark.parametrize("edit,match", [
    (lambda s: s.pop("speed"), r"sample Synthetic_Embedded_Route0_Weather0:20: key 'speed' missing"),
    (lambda s: s.update(images=np.zeros((2, 56, 56), np.uint8)), r"key 'images' must be uint8 \[N, H, W, 3\]"),
    (lambda s: s.update(images=np.zeros((2, 56, 56, 3), np.float32)), "key 'images' must be uint8"),
    (lambda s: s.update(waypoints=np.zeros((3, 2))), r"key 'waypoints' must be finite \[4, 2\]"),
    (lambda s: s.update(target_point=[np.nan, 0.0]), "key 'target_point' must be finite"),
    (lambda s: s.update(command=7), "unknown RoadOption id 7"),
    (lambda s: s.update(world_target=torch.zeros(2, 3, 9)), r"key 'world_target' must be float \[2, 3, 8\]"),
    (lambda s: s.pop("world_target"), "key 'world_target' missing"),
    (lambda s: s.pop("cot"), "key 'cot' missing"),
    (lambda s: s.update(cot=3), "key 'cot' must be str or None"),
    (lambda s: s.update(history=s["history"][:1]), "key 'history' has 1 frames"),
])
def test_bad_samples_name_the_key(tmp_path, edit, match):
    proc = processor(tmp_path, world="features")
    s = make_sample(0, proc.cfg)
    edit(s)
    with pytest.raises(SampleError, match=match):
        proc([s])


def test_bad_codes_are_rejected(tmp_path):
    proc = processor(tmp_path, world="codes")
    s = make_sample(0, proc.cfg)
    s["world_target"] = torch.full((2, 3), 16)
    with pytest.raises(SampleError, match=r"codes outside \[0, 16\)"):
        proc([s])
    s["world_target"] = torch.zeros(2, 3)
    with pytest.raises(SampleError, match="must be int"):
        proc([s])


def test_works_as_a_dataloader_collate(tmp_path):
    proc = processor(tmp_path, world="features")
    data = [make_sample(i, proc.cfg) for i in range(4)]
    loader = torch.utils.data.DataLoader(data, batch_size=2, collate_fn=proc)
    batches = list(loader)
    assert len(batches) == 2 and batches[1].batch_size == 2
    assert batches[1].meta[0] == {"clip": "Synthetic_Embedded_Route2_Weather0", "frame": 22}
    from lightning.fabric.utilities.apply_func import move_data_to_device

    moved = move_data_to_device(batches[0], torch.device("cpu"))  # what Lightning does with a batch
    assert type(moved).__name__ == "ModelBatch" and moved.input_ids.equal(batches[0].input_ids)
    assert moved.vision_tokens == batches[0].vision_tokens and moved.pixel_values.shape == batches[0].pixel_values.shape
