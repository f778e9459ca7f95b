"""The teacher-forced forward pass: output shapes, loss switches, the query path, cached vision."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from deepsight.model.config import ConfigError, LossWeights
from deepsight.model.deepsight import DeepSightModel, qwen2_5_vl_3b_config
from deepsight.model.text import COMMANDS, EGO_DIM, ego_dim, ego_text, ego_vector
from deepsight.model.tokenizer import TokenIds, build_tokenizer
from tests.test_model_common import CAMS, HIST, make_sample, tiny_cfg, tiny_model


def batch_of(model: DeepSightModel, n: int = 3, **kw):
    return model.make_processor()([make_sample(i, model.cfg, **kw) for i in range(n)])


@pytest.mark.parametrize("world,cot,keys", [
    ("features", True, {"traj", "cot", "world"}),
    ("features", False, {"traj", "world"}),
    ("codes", True, {"traj", "cot", "world"}),
    ("none", True, {"traj", "cot"}),
    ("none", False, {"traj"}),
])
def test_outputs_and_loss_terms_follow_the_switches(tmp_path, world, cot, keys):
    model = tiny_model(tmp_path, world=world, cot=cot, loss=LossWeights(traj=1.0, cot=0.7, world=0.5))
    b = batch_of(model)
    out = model(b)
    assert set(out.losses) == keys
    assert all(torch.isfinite(v) and v > 0 for v in out.losses.values())
    w = {"traj": 1.0, "cot": 0.7, "world": 0.5}
    assert torch.allclose(out.loss, sum(w[k] * v for k, v in out.losses.items()))
    assert out.traj_logits.shape == (3, 4, 32 * 16)  # [B, A, K]
    V = model.vlm.get_input_embeddings().num_embeddings
    if cot:  # sample 1 has "Hard. ..." (think + text + /think), samples 0 and 2 the placeholder
        n_cot = int((b.label_kind == 1).sum())
        assert out.cot_logits.shape == (n_cot, V) and n_cot > 2 + 2
    else:
        assert out.cot_logits is None
    assert (out.world_pred.shape == (3, 2, 3, 8)) if world == "features" else out.world_pred is None
    assert (out.code_logits.shape == (3, 6, 16)) if world == "codes" else out.code_logits is None
    if world == "none":
        assert not b.query_mask.any() and not hasattr(model, "world_queries")


def test_losses_match_transformers_own_forward(tmp_path):
    """Our prefill (image scatter, query scatter, 3-D rope positions, target-only logits)
    against Qwen2_5_VLForConditionalGeneration.forward on the same batch and labels."""
    model = tiny_model(tmp_path, world="features").eval()
    b = batch_of(model)
    with torch.no_grad():
        out = model(b)
        embeds = model.vlm.get_input_embeddings()(b.input_ids)
        q = model.world_queries.reshape(1, -1, 64).expand(3, -1, -1)
        embeds = embeds.masked_scatter(b.query_mask.unsqueeze(-1), q)  # queries written in, as stack.md says
        ego = (b.input_ids == model.ids.ego_state).unsqueeze(-1)  # and the ego MLP's token
        embeds = embeds.masked_scatter(ego, model.ego_mlp(b.ego))
        for kind, name in ((2, "traj"), (1, "cot")):
            labels = b.labels.masked_fill(b.label_kind != kind, -100)
            hf = model.vlm(input_ids=b.input_ids, inputs_embeds=embeds, attention_mask=b.attention_mask,
                           pixel_values=b.pixel_values, image_grid_thw=b.image_grid_thw,
                           mm_token_type_ids=b.mm_token_type_ids, labels=labels)
            assert torch.allclose(hf.loss, out.losses[name], atol=1e-5), name


def test_world_loss_reaches_the_queries_and_vision_is_frozen(tmp_path):
    model = tiny_model(tmp_path, world="features")
    model.train()
    assert not model.vlm.model.visual.training and model.vlm.model.language_model.training
    out = model(batch_of(model))
    out.losses["world"].backward()
    assert model.world_queries.grad is not None and model.world_queries.grad.abs().sum() > 0
    assert model.world_head.weight.grad.abs().sum() > 0
    assert all(p.grad is None and not p.requires_grad for p in model.vlm.model.visual.parameters())
    counts = model.count_parameters()
    assert counts["total"] == sum(p.numel() for p in model.parameters())
    assert counts["trainable"] == counts["total"] - counts["vision"]
    assert counts["world"] == 2 * 3 * 64 + 64 * 8 + 8 and counts["lm_head"] == 0  # tied lm_head


def test_trajectory_attends_to_the_queries(tmp_path):
    model = tiny_model(tmp_path, world="features").eval()
    b = batch_of(model)
    with torch.no_grad():
        before = model(b)
        model.world_queries[1, 2] += 0.5  # one query token of the second frame
        after = model(b)
    assert (after.traj_logits - before.traj_logits).abs().max() > 1e-4
    assert (after.cot_logits - before.cot_logits).abs().max() > 1e-4
    # causality: the first frame's features come before the changed query and do not move
    assert torch.allclose(after.world_pred[:, 0], before.world_pred[:, 0], atol=1e-6)
    assert not torch.allclose(after.world_pred[:, 1], before.world_pred[:, 1], atol=1e-4)


def test_ego_state_token_carries_the_numbers(tmp_path):
    model = tiny_model(tmp_path, world="none").eval()
    b = batch_of(model)
    assert ((b.input_ids == model.ids.ego_state).sum(1) == 1).all() and b.ego.shape == (3, EGO_DIM)
    faster = replace(b, ego=b.ego.clone())
    faster.ego[:, 0] += 0.5  # +5 m/s in the vector only; the ego text is unchanged
    with torch.no_grad():
        d = (model(faster).traj_logits - model(b).traj_logits).abs().max()
    assert d > 1e-4
    off = tiny_model(tmp_path, world="none", ego_embedding=False)
    b_off = batch_of(off)
    assert b_off.ego is None and not (b_off.input_ids == off.ids.ego_state).any() and not hasattr(off, "ego_mlp")
    assert b_off.input_ids.shape[1] == b.input_ids.shape[1] - 1


def test_far_route_point_enters_the_text_and_the_vector(tmp_path):
    near = tiny_model(tmp_path, world="none").eval()
    far = tiny_model(tmp_path, world="none", ego_far_route=True).eval()
    s = make_sample(1, far.cfg)
    b_near, b_far = near.make_processor()([s]), far.make_processor()([s])
    assert b_far.ego.shape == (1, ego_dim(True)) and ego_dim(True) == EGO_DIM + 2 + len(COMMANDS)
    assert torch.equal(b_far.ego[0, :EGO_DIM], b_near.ego[0])
    assert b_far.ego[0, EGO_DIM:EGO_DIM + 2].tolist() == pytest.approx((s["far_point"] / 50.0).tolist())
    assert b_far.ego[0, EGO_DIM + 2 + sorted(COMMANDS).index(s["command_far"])] == 1
    text = ego_text(5.0, [0, 0], [10.0, 0.0], 4, far=([48.0, -9.5], 2))
    assert text.endswith("command follow lane. far +48.0 -09.5 turn right.")
    assert b_far.input_ids.shape[1] > b_near.input_ids.shape[1]  # the far text is in the prompt
    del s["command_far"]
    with pytest.raises(ValueError, match="command_far"):
        far.make_processor()([s])
    near.make_processor()([s])  # without model.ego_far_route the key is not needed


def test_ego_vector_scales_and_command():
    v = ego_vector(5.0, [1.0, -2.5], [20.0, -4.0], 4)
    assert v[:5].tolist() == pytest.approx([0.5, 0.2, -0.5, 1.0, -0.2])
    onehot = v[5:]
    assert onehot.sum() == 1 and onehot[sorted(COMMANDS).index(4)] == 1
    with pytest.raises(ValueError, match="unknown RoadOption id 9"):
        ego_vector(5.0, [0, 0], [0, 0], 9)


def test_cached_vision_forward_equals_uncached(tmp_path):
    model = tiny_model(tmp_path, world="features").eval()
    proc = model.make_processor()
    samples = [make_sample(i, model.cfg) for i in range(3)]
    b = proc(samples)
    with torch.no_grad():
        ref = model(b)
        embeds = model.encode_images(b.pixel_values, b.image_grid_thw)  # what a cache stores
        assert embeds.shape == (sum(b.vision_tokens), 64)
        via_arg = model(b, image_embeds=embeds)
        # per-sample cache entries, split by vision_tokens and put back into the samples
        for s, e in zip(samples, embeds.split(b.vision_tokens), strict=True):
            s["image_embeds"] = e.clone()
            del s["images"], s["history"]
        cached = proc(samples)
        via_batch = model(cached)
    assert cached.pixel_values is None
    for out in (via_arg, via_batch):
        assert torch.allclose(out.loss, ref.loss, atol=1e-6)
        assert torch.allclose(out.traj_logits, ref.traj_logits, atol=1e-5)
        assert torch.allclose(out.world_pred, ref.world_pred, atol=1e-6)


def test_left_padding_does_not_change_a_sample(tmp_path):
    model = tiny_model(tmp_path, world="features").eval()
    proc = model.make_processor()
    samples = [make_sample(i, model.cfg) for i in range(3)]  # different lengths (CoT text vs placeholder)
    with torch.no_grad():
        together = model(proc(samples))
        alone = [model(proc([s])) for s in samples]
    assert len({int(proc([s]).input_ids.shape[1]) for s in samples}) == 2
    for i, a in enumerate(alone):
        assert torch.allclose(together.traj_logits[i], a.traj_logits[0], atol=1e-4)
        assert torch.allclose(together.world_pred[i], a.world_pred[0], atol=1e-5)


def test_image_tokens_get_3d_rope_positions(tmp_path):
    model = tiny_model(tmp_path, world="none")
    b = batch_of(model, n=1)
    pos = model._positions(b.input_ids, b.mm_token_type_ids, b.image_grid_thw, b.attention_mask)  # [3, 1, L]
    img = b.input_ids[0] == model.ids.image_pad
    first = pos[:, 0, img][:, :4]  # the 2 x 2 merged tokens of the first image
    assert first[0].unique().numel() == 1  # one temporal index
    assert first[1].tolist() == [first[1, 0]] * 2 + [first[1, 0] + 1] * 2  # rows
    assert first[2].tolist() == [first[2, 0], first[2, 0] + 1] * 2  # columns
    text = ~img & b.attention_mask[0].bool()
    assert (pos[0, 0, text] == pos[1, 0, text]).all()  # text: the same 1-D index on all three axes
    assert int(pos.max()) < int(b.attention_mask.sum())  # images take fewer positions than tokens


def test_gradient_checkpointing_gives_the_same_gradients(tmp_path):
    grads = []
    for ckpt in (False, True):
        model = tiny_model(tmp_path, world="features", gradient_checkpointing=ckpt).train()
        layer = model.vlm.model.language_model.layers[0]
        calls = []
        if ckpt:
            def counted(*a, _inner=layer._gradient_checkpointing_func, _calls=calls, **k):
                _calls.append(1)
                return _inner(*a, **k)

            layer._gradient_checkpointing_func = counted
        out = model(batch_of(model))
        out.loss.backward()
        assert len(calls) == int(ckpt)  # the layer really ran under checkpointing
        grads.append((out.loss.detach(), model.world_queries.grad.clone()))
    assert torch.allclose(grads[0][0], grads[1][0], atol=1e-6)
    assert torch.allclose(grads[0][1], grads[1][1], atol=1e-6)


def test_3b_config_matches_paper_tables_9_and_10(tmp_path):
    cfg = tiny_cfg(tmp_path, world="features")
    ids = TokenIds.resolve(build_tokenizer(cfg), cfg)
    c = qwen2_5_vl_3b_config(ids)  # a config only: 3B weights are never built on CPU
    v, t = c.vision_config, c.text_config
    assert (v.depth, v.hidden_size, v.num_heads, v.patch_size) == (32, 1280, 16, 14)  # Table 9
    assert (t.num_hidden_layers, t.hidden_size, t.num_key_value_heads) == (36, 2048, 2)  # Table 10
    assert t.hidden_size // t.num_attention_heads == 128  # head size
    assert v.out_hidden_size == t.hidden_size and sum(t.rope_parameters["mrope_section"]) == 64
    assert t.vocab_size == 151936 and c.tie_word_embeddings
    assert c.image_token_id == ids.image_pad


def test_pretrained_loads_from_a_local_folder_and_only_grows_embeddings(tmp_path):
    """`pretrained` reads a saved Qwen2.5-VL folder (here a tiny one); the embedding matrix
    grows when the tokenizer outgrows it and never shrinks."""
    src = tiny_model(tmp_path, world="none")
    folder = tmp_path / "local-qwen"
    src.vlm.save_pretrained(folder)
    src.tokenizer.save_pretrained(folder)
    rows = src.vlm.get_input_embeddings().num_embeddings
    for world, grows in (("none", False), ("codes", True)):  # codes mode adds 100 code tokens
        cfg = tiny_cfg(tmp_path, world=world, backbone="qwen2_5_vl_3b", pretrained=str(folder))
        if world == "codes":
            cfg.world = replace(cfg.world, codebook_size=100)
        model = DeepSightModel.from_config(cfg)
        new_rows = model.vlm.get_input_embeddings().num_embeddings
        assert new_rows >= len(model.tokenizer) and new_rows >= rows and (new_rows > rows) == grows
        if not grows:
            assert torch.equal(model.vlm.lm_head.weight, src.vlm.lm_head.weight)  # the saved weights
        assert model.ids.image_pad == src.ids.image_pad
        out = model(model.make_processor()([make_sample(i, cfg) for i in range(2)]))
        assert torch.isfinite(out.loss)


def test_forward_needs_targets(tmp_path):
    model = tiny_model(tmp_path, world="none")
    s = make_sample(0, model.cfg)
    b = model.make_processor()([s], targets=False)
    with pytest.raises(ValueError, match="batch with targets"):
        model(b)
    assert b.vision_tokens == [(CAMS + HIST) * 4]


def test_fourier_action_init_makes_neighbouring_cells_alike(tmp_path):
    model = tiny_model(tmp_path, world="none")
    a0, K = model.ids.action_first, model.ids.action_count
    emb = model.vlm.get_input_embeddings().weight.detach()
    acts = emb[a0: a0 + K]  # [K, H], K = 32 x 16 cells, token k = ix * 16 + iy
    cos = torch.nn.functional.cosine_similarity
    near = cos(acts[5 * 16 + 4], acts[5 * 16 + 5], dim=0)  # neighbours across y
    near_x = cos(acts[5 * 16 + 4], acts[6 * 16 + 4], dim=0)  # neighbours across x
    far = cos(acts[5 * 16 + 4], acts[25 * 16 + 12], dim=0)
    assert near > 0.8 and near_x > 0.8 and far < 0.5
    assert acts.std() == pytest.approx(float(emb[:a0].std()), rel=1e-3)  # the scale of the other rows
    assert len({tuple(r.tolist()) for r in acts}) == K  # every cell its own embedding
    plain = tiny_model(tmp_path, world="none", action_init="random")
    p = plain.vlm.get_input_embeddings().weight.detach()[a0: a0 + K]
    assert cos(p[5 * 16 + 4], p[5 * 16 + 5], dim=0).abs() < 0.5  # unrelated without it


def test_random_frozen_vision_tower_is_shared_across_run_seeds(tmp_path):
    # runs with different seeds share one "pretrained" tower (and so one feature cache)...
    a, b = (tiny_model(tmp_path, seed=s) for s in (0, 1))
    va, vb = (dict(m.vlm.model.visual.named_parameters()) for m in (a, b))
    assert all(torch.equal(va[k], vb[k]) for k in va)
    la, lb = (dict(m.vlm.model.language_model.named_parameters()) for m in (a, b))
    assert not all(torch.equal(la[k], lb[k]) for k in la)  # ...while the LLM still follows the seed
    c, d = (tiny_model(tmp_path, seed=s, vision_seed=None) for s in (0, 1))
    vc, vd = (dict(m.vlm.model.visual.named_parameters()) for m in (c, d))
    assert not all(torch.equal(vc[k], vd[k]) for k in vc)


@pytest.mark.parametrize("scheme", ["grid", "pixel_offset"])
def test_soft_trajectory_labels_weigh_cells_by_distance(tmp_path, scheme):
    """loss.traj_sigma: each action target becomes a Gaussian over the tokens around it
    (same axis for pixel_offset); a vanishing sigma is the one-hot CE again."""
    model = tiny_model(tmp_path, scheme=scheme, loss=LossWeights(traj_sigma=1.0))
    a = model.actions
    xy = a.coordinates()
    j = int(np.argmin(np.abs(xy[:, 0] - (0 if scheme == "pixel_offset" else 10.0)) + np.abs(xy[:, 1] - 2.0)))
    q = model._soft_action_targets(torch.tensor([j]))[0].numpy()
    assert q.sum() == pytest.approx(1.0, abs=1e-5) and q.argmax() == j
    if scheme == "grid":
        d2 = ((xy - xy[j]) ** 2).sum(1)
    else:
        d2 = np.where(xy[:, 0] == xy[j, 0], (xy[:, 1] - xy[j, 1]) ** 2, np.inf)
        assert q[xy[:, 0] != xy[j, 0]].max() == 0.0  # an x token never weighs a y token
    near = int(np.argmin(np.where(d2 > 0, d2, np.inf)))  # a closest other token
    assert q[near] / q[j] == pytest.approx(np.exp(-d2[near] / 2), rel=1e-4)

    b = batch_of(model)
    with torch.no_grad():
        soft = model(b).losses["traj"]
        model.cfg.loss = LossWeights(traj_sigma=1e-3)  # far below a cell: the one-hot label
        sharp = model(b).losses["traj"]
        model.cfg.loss = LossWeights()
        hard = model(b).losses["traj"]
    assert sharp == pytest.approx(float(hard), rel=1e-5) and torch.isfinite(soft)


def test_soft_labels_rank_a_near_miss_above_a_far_one(tmp_path):
    """The point of traj_sigma: logits that put the mass 1 cell from the label lose less than
    logits 10 cells away; one-hot CE scores both the same."""
    model = tiny_model(tmp_path, loss=LossWeights(traj_sigma=1.0))
    a, K = model.actions, model.ids.action_count
    xy = a.coordinates()
    j = int(np.argmin(np.abs(xy[:, 0] - 10) + np.abs(xy[:, 1])))
    near = int(np.argmin(np.abs(xy[:, 0] - 10) + np.abs(xy[:, 1] - 1)))
    far = int(np.argmin(np.abs(xy[:, 0] - 10) + np.abs(xy[:, 1] - 7)))
    q = model._soft_action_targets(torch.tensor([j]))

    def loss(peak: int) -> float:
        logits = torch.zeros(1, K)
        logits[0, peak] = 8.0
        return float(-(q * logits.log_softmax(-1)).sum())

    assert loss(j) < loss(near) < loss(far)


def test_negative_traj_sigma_is_refused():
    with pytest.raises(ConfigError, match="loss.traj_sigma"):
        LossWeights(traj_sigma=-0.5)
    with pytest.raises(ConfigError, match="loss.traj_first"):
        LossWeights(traj_first=0.0)


def test_traj_first_weighs_each_samples_first_action_token(tmp_path):
    """loss.traj_first = w: L_traj = (w * sum(first) + sum(rest)) / (w * B + n_rest), the
    first action token of each sample against the other trajectory tokens (actions, end)."""
    from deepsight.model.processor import IGNORE, KIND_TRAJ

    model = tiny_model(tmp_path)
    b = batch_of(model)
    n = int((b.label_kind[:, 1:] == KIND_TRAJ)[b.labels[:, 1:] != IGNORE].sum())  # trajectory targets
    B = b.batch_size

    def traj(w: float) -> float:
        model.cfg.loss = LossWeights(traj_first=w)
        with torch.no_grad():
            return float(model(b).losses["traj"])

    plain, first = traj(1.0), traj(1e7)  # a huge weight leaves the first tokens' mean
    rest = (plain * n - first * B) / (n - B)
    assert abs(first - rest) > 1e-3  # the two groups differ, so the weighting shows
    assert traj(3.0) == pytest.approx((3 * B * first + (n - B) * rest) / (3 * B + n - B), rel=1e-4)
