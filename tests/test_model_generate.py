"""Inference: one prefill, greedy KV-cache decoding under the grammar, counted failures."""

from __future__ import annotations

import numpy as np
import torch

from deepsight.conventions import constant_velocity
from deepsight.model.deepsight import DeepSightModel
from tests.test_model_common import make_sample, tiny_model


def push(model: DeepSightModel, boosts: dict[int, float]) -> None:
    """Bias the LM head so that greedy decoding prefers the given tokens."""
    head = model.vlm.lm_head
    bias = torch.zeros(head.out_features)
    for t, v in boosts.items():
        bias[t] = v
    head.bias = torch.nn.Parameter(bias)


def batch_of(model: DeepSightModel, n: int = 3, **kw):
    return model.make_processor()([make_sample(i, model.cfg) for i in range(n)], **kw)


def test_predict_outputs_and_world_features(tmp_path):
    model = tiny_model(tmp_path, world="features").eval()
    b = batch_of(model)
    preds = model.predict(b)
    with torch.no_grad():
        teacher = model(b).world_pred  # the same prefill positions, teacher-forced
    assert len(preds) == 3
    ids = model.ids
    for i, p in enumerate(preds):
        assert p.waypoints.shape == (4, 2) and p.waypoints.dtype == np.float32
        assert p.world.shape == (2, 3, 8) and torch.allclose(p.world, teacher[i], atol=1e-5)
        assert p.codes is None
        assert p.tokens[0] in (ids.think_start, ids.cot_none)
        assert p.tokens[-6] == ids.traj_start  # then 4 constrained action tokens and the end
        acts = p.tokens[-5:-1]
        assert all(model.actions.is_action(t) for t in acts)
        if p.ok:
            assert p.tokens[-1] == ids.traj_end and np.allclose(p.waypoints, model.actions.cell_centres(acts))
        else:  # an untrained model may not close the span: then a counted failure with the fallback
            assert p.reason and np.allclose(p.waypoints, constant_velocity(float(b.speed[i])))


def test_batched_generation_equals_one_by_one(tmp_path):
    model = tiny_model(tmp_path, world="features").eval()
    proc = model.make_processor()
    samples = [make_sample(i, model.cfg) for i in range(3)]
    together = model.predict(proc(samples))
    for s, p in zip(samples, together, strict=True):
        alone = model.predict(proc([s]))[0]
        assert alone.tokens == p.tokens and np.array_equal(alone.waypoints, p.waypoints)


def test_generation_batch_without_targets(tmp_path):
    model = tiny_model(tmp_path, world="none", cot=False).eval()
    samples = [make_sample(i, model.cfg) for i in range(2)]
    for s in samples:
        del s["waypoints"], s["cot"]
    preds = model.predict(model.make_processor()(samples, targets=False))
    assert [len(p.tokens) for p in preds] == [5, 5]  # <|traj_start|> ends the prompt: 4 actions + end
    assert all(p.world is None and p.cot is None for p in preds)


def test_codes_are_generated_one_by_one_before_cot_and_trajectory(tmp_path):
    model = tiny_model(tmp_path, world="codes").eval()
    ids = model.ids
    push(model, {ids.image_pad: 30.0})  # a token no span allows: only the constraints keep it out
    p = model.predict(batch_of(model, n=1))[0]
    t = p.tokens
    assert all(ids.code_first <= x < ids.code_first + 16 for x in t[:6])  # F * T = 6 codes first
    assert t[6] == ids.code_end and t[7] in (ids.think_start, ids.cot_none)
    i = t.index(ids.traj_start)
    assert i > 7 and all(model.actions.is_action(x) for x in t[i + 1: i + 5])
    assert p.codes.shape == (2, 3) and p.codes.tolist() == (torch.tensor(t[:6]) - ids.code_first).view(2, 3).tolist()
    # the end token is never forced: the pushed token comes out there, a counted failure
    assert t[-1] == ids.image_pad and not p.ok and "expected end token" in p.reason


def test_malformed_generations_fail_with_the_fallback(tmp_path):
    model = tiny_model(tmp_path, world="features").eval()
    ids = model.ids
    text = model.tokenizer(" stop", add_special_tokens=False)["input_ids"][0]
    push(model, {text: 50.0})
    b = batch_of(model, n=2)
    before = model.actions.counts["decode_failed"]
    for constrained, reason in ((True, "expected end token after 4 action tokens"),
                                (False, "CoT span must open with <think> or <|cot_none|>")):
        for i, p in enumerate(model.predict(b, constrained=constrained)):
            assert not p.ok and p.reason.startswith(reason)
            assert np.allclose(p.waypoints, constant_velocity(float(b.speed[i])))
    assert model.actions.counts["decode_failed"] == before + 4
    # constrained: the CoT opened, ran to max_cot_tokens on the pushed word and was closed by force
    p = model.predict(b)[0]
    assert p.tokens[0] == ids.think_start and p.cot_truncated
    assert p.cot == model.tokenizer.decode([text]) * model.cfg.model.max_cot_tokens


def test_well_formed_generation_decodes_to_cell_centres(tmp_path):
    model = tiny_model(tmp_path, world="none").eval()
    ids = model.ids
    push(model, {ids.cot_none: 40.0, ids.traj_end: 60.0})
    p = model.predict(batch_of(model, n=1))[0]
    assert p.ok and p.reason is None and p.cot is None and not p.cot_truncated
    assert p.tokens[:2] == [ids.cot_none, ids.traj_start] and p.tokens[-1] == ids.traj_end
    assert np.allclose(p.waypoints, model.actions.cell_centres(p.tokens[2:6]))


def test_pixel_offset_generation_alternates_axes(tmp_path):
    model = tiny_model(tmp_path, world="none", cot=False, scheme="pixel_offset").eval()
    push(model, {model.ids.traj_end: 60.0})
    p = model.predict(batch_of(model, n=1))[0]
    first, n = model.ids.action_first, 511
    assert len(p.tokens) == 9 and p.ok
    assert all(first <= t < first + n for t in p.tokens[0:8:2])  # x offsets
    assert all(first + n <= t < first + 2 * n for t in p.tokens[1:8:2])  # y offsets


def test_kv_cache_decoding_matches_a_full_forward(tmp_path):
    """Hidden states of the cached one-token steps equal one uncached pass over prompt +
    generated tokens, so the cache and the decode-time rope positions agree with the prefill."""
    model = tiny_model(tmp_path, world="codes").eval()
    b = batch_of(model, n=2)
    preds = model.predict(b, constrained=False)
    for i, p in enumerate(preds):
        one = model.make_processor()([make_sample(i, model.cfg)])
        with torch.no_grad():
            d = model._prefill(one)
            stepped = []
            for t in p.tokens[:-1]:
                model._step(d, torch.tensor([t]))
                stepped.append(d.hidden[0, -1])
            n = d.prompt_ids.shape[1]
            seq = torch.cat([d.prompt_ids[0], torch.tensor(p.tokens[:-1])])[None]  # [1, n + k]
            types = torch.cat([one.mm_token_type_ids[0, :n], torch.zeros(len(p.tokens) - 1, dtype=torch.int)])
            full = torch.ones_like(seq)
            x = model._embed(one, seq, None)
            h = model._llm(x, model._positions(seq, types[None], one.image_grid_thw, full), full).last_hidden_state
        assert len(stepped) >= 6 + 2 + 4
        assert torch.allclose(torch.stack(stepped), h[0, n:], atol=1e-4)


def test_subcell_decoding_keeps_the_tokens_and_moves_points_within_the_window(tmp_path):
    model = tiny_model(tmp_path, world="none").eval()
    push(model, {model.ids.cot_none: 40.0, model.ids.traj_end: 60.0})
    batch = batch_of(model, n=2)
    plain, sub = model.predict(batch), model.predict(batch, subcell=1)
    cell = model.actions.cfg.cell
    for p, s in zip(plain, sub, strict=True):
        assert s.ok and s.tokens == p.tokens  # the greedy tokens (the decisions) are the same
        assert np.abs(s.waypoints - p.waypoints).max() <= cell + 1e-6  # within one cell of the centres
        assert not np.allclose(s.waypoints, p.waypoints)  # random weights: mass on the neighbours
    assert np.array_equal(model.predict(batch, subcell=0)[0].waypoints, plain[0].waypoints)
