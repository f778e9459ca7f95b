"""The world objective (`deepsight.model.world_objective`): one object per world mode that
the tokenizer, processor and model ask; here its sequence, targets and vocabulary."""

from __future__ import annotations

import pytest
import torch

from deepsight.model.processor import DeepSightProcessor, SampleError
from deepsight.model.tokenizer import TokenIds, build_tokenizer
from deepsight.model.world_objective import (
    KIND_CODE,
    CodeWorld,
    FeatureWorld,
    NoWorld,
    world_objective,
)
from tests.test_model_common import WORLD, make_sample, tiny_cfg


@pytest.mark.parametrize("mode,cls", [("none", NoWorld), ("features", FeatureWorld), ("codes", CodeWorld)])
def test_one_objective_per_mode_and_its_span_in_the_sequence(tmp_path, mode, cls):
    cfg = tiny_cfg(tmp_path, world=mode, cot=False)
    world = world_objective(cfg.world)
    assert type(world) is cls and world.mode == mode
    tok = build_tokenizer(cfg)
    ids = TokenIds.resolve(tok, cfg)
    proc = DeepSightProcessor(cfg, tok)
    sample = make_sample(0, cfg)
    row = proc([sample]).input_ids[0].tolist()
    prompt = world.prompt_tokens(ids)
    span = prompt + [t for toks, _, _ in world.target_segments(ids, sample.get("world_target")) for t in toks]
    start = row.index(ids.traj_start) - len(span)
    assert row[start: start + len(span)] == span  # the world span sits right before the trajectory
    gen = proc([sample], targets=False)
    # generation starts after <|code_start|> for codes, else after <|traj_start|>
    assert int(gen.prompt_lengths[0]) == (start + 1 if mode == "codes" else row.index(ids.traj_start) + 1)
    assert len(world.token_strings()) == (16 if mode == "codes" else 0)
    if mode == "codes":
        assert ids.code_count == 16 and [k for _, k, lab in world.target_segments(ids, sample["world_target"])
                                          if lab] == [KIND_CODE]


@pytest.mark.parametrize("mode", ["features", "codes"])
def test_targets_are_checked_and_faked_in_their_form(tmp_path, mode):
    world = world_objective(WORLD[mode])
    for random in (False, True):
        assert world.target_error(world.fake_target(random)) is None
    assert "world_target" in world.target_error(torch.zeros(1, 2))
    cfg = tiny_cfg(tmp_path, world=mode)
    proc = DeepSightProcessor(cfg, build_tokenizer(cfg))
    bad = {**make_sample(0, cfg), "world_target": torch.zeros(7)}
    with pytest.raises(SampleError, match=r"Synthetic_Embedded_Route0_Weather0:20: key 'world_target' must be"):
        proc([bad])
    missing = {k: v for k, v in make_sample(0, cfg).items() if k != "world_target"}
    with pytest.raises(SampleError, match=f"key 'world_target' missing \\(world.mode={mode}\\)"):
        proc([missing])
    assert proc([missing], targets=False).world_target is None  # generation needs no target


def test_codes_outside_the_codebook_are_refused():
    assert "outside [0, 16)" in world_objective(WORLD["codes"]).target_error(torch.full((2, 3), 16))
    assert world_objective(WORLD["none"]).fake_target() is None
