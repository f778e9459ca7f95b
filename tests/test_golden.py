"""Golden figures: refactors keep behaviour exactly (same seed, same drive, same record,
same model losses and tokens).

The fingerprints in tests/golden/ were recorded before code moved. drives.json: a change
that alters one changes what the world does or how it is scored (steps, status and
infractions exact; the trace every TRACE_EVERY steps to TRACE_ABS: a sha256 of the whole
trace held on one CPU and not on another, whose vectorised maths rounds the last bit
differently). model.json: a tiny
random-weight model per world objective (features, codes, none), its losses on a fixed
batch before and after a few optimiser steps (to 1e-5 relative: float sums may reorder)
and its greedy tokens (exact); a change there changes what the model learns or says.
train.json: the validation figures of tests/test_train.py's fixed-seed tiny runs
(`match_golden`, checked where those runs already happen). Regenerate only for an
intended behaviour change, and say so in the commit:

    python -m tests.test_golden --write
    DEEPSIGHT_WRITE_GOLDEN=1 python -m pytest tests/test_train.py -k writes_checkpoint
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import pytest
import torch

from deepsight.evaluate import drive
from deepsight.sim.agents import ConstantSpeedAgent, ExpertAgent
from deepsight.sim.routes import load_routes
from deepsight.sim.world import World
from tests.conftest import ROOT, one_thread
from tests.test_model_common import make_sample, tiny_model

GOLDEN = Path(__file__).parent / "golden" / "drives.json"
GOLDEN_MODEL = GOLDEN.with_name("model.json")
WORLDS = ("features", "codes", "none")
STEPS = 3
AGENTS = {"expert": ExpertAgent, "constant_speed": ConstantSpeedAgent}
ROUTES = ("HardBreakRoute", "ParkedObstacleTwoWays", "SignalizedJunctionLeftTurn")
MAX_STEPS = 400
TRACE_EVERY = 20
TRACE_KEYS = ("x", "y", "yaw", "speed", "throttle", "steer", "brake")
TRACE_ABS = 1e-3  # metres, radians, m/s and control units alike


def fingerprints() -> dict[str, dict]:
    routes = {r.scenario: r for r in load_routes(ROOT / "conf" / "routes" / "dev10.yaml")}
    out = {}
    for name, agent in AGENTS.items():
        for scenario in ROUTES:
            record, steps, trace = drive(agent(), routes[scenario], World(), max_steps=MAX_STEPS)
            out[f"{name}/{scenario}"] = {
                "steps": steps, "status": record["status"],
                "score_composed": record["scores"]["score_composed"],
                "infractions": {k: len(v) for k, v in record["infractions"].items() if v},
                "trace": [[round(float(row[k]), 6) for k in TRACE_KEYS] for row in trace[::TRACE_EVERY]]}
    return out


def test_drives_match_the_golden_fingerprints():
    assert GOLDEN.is_file(), f"{GOLDEN} is missing: python -m tests.test_golden --write"
    want = json.loads(GOLDEN.read_text())
    got = fingerprints()
    assert set(got) == set(want)
    for key, w in want.items():
        g = got[key]
        assert {k: g[k] for k in ("steps", "status", "infractions")} == \
            {k: w[k] for k in ("steps", "status", "infractions")}, key
        assert g["score_composed"] == pytest.approx(w["score_composed"], rel=1e-9), key
        for i, (gr, wr) in enumerate(zip(g["trace"], w["trace"], strict=True)):
            assert gr == pytest.approx(wr, abs=TRACE_ABS), f"{key}: step {i * TRACE_EVERY} {TRACE_KEYS}"


def model_fingerprint(world: str, tmp: Path) -> dict:
    """Losses before and after STEPS AdamW steps on 4 fixed samples, then greedy tokens."""
    with one_thread():  # one reduction order: the figures do not depend on the core count
        model = tiny_model(tmp, world=world)
        b = model.make_processor()([make_sample(i, model.cfg) for i in range(4)])
        opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=3e-3)
        model.train()
        losses = []
        for _ in range(STEPS + 1):
            out = model(b)
            losses.append({k: float(v.detach()) for k, v in sorted(out.losses.items())})
            opt.zero_grad()
            out.loss.backward()
            opt.step()
        preds = model.eval().predict(b)
    return {"losses": losses, "tokens": [p.tokens for p in preds], "reasons": [p.reason for p in preds]}


def match_golden(name: str, key: str, got: dict[str, float], rel: float = 1e-5) -> None:
    """Assert `got` equals tests/golden/<name>.json[key] (floats to `rel`, NaN equal to
    NaN); with DEEPSIGHT_WRITE_GOLDEN=1 record it there instead."""
    path = GOLDEN.with_name(f"{name}.json")
    table = json.loads(path.read_text()) if path.is_file() else {}
    if os.environ.get("DEEPSIGHT_WRITE_GOLDEN") == "1":
        table[key] = got
        path.write_text(json.dumps(table, indent=1, sort_keys=True) + "\n")
        return
    assert key in table, f"{path} has no {key}: DEEPSIGHT_WRITE_GOLDEN=1 python -m pytest ..."
    want = table[key]
    assert sorted(got) == sorted(want), key
    for k, w in want.items():
        g = got[k]
        assert (math.isnan(g) and math.isnan(w)) or g == pytest.approx(w, rel=rel, abs=1e-9), f"{key}: {k}"


@pytest.mark.parametrize("world", WORLDS)
def test_model_matches_the_golden_fingerprint(world, tmp_path):
    assert GOLDEN_MODEL.is_file(), f"{GOLDEN_MODEL} is missing: python -m tests.test_golden --write"
    want = json.loads(GOLDEN_MODEL.read_text())[world]
    got = model_fingerprint(world, tmp_path)
    assert got["tokens"] == want["tokens"] and got["reasons"] == want["reasons"]
    for step, (g, w) in enumerate(zip(got["losses"], want["losses"], strict=True)):
        assert g.keys() == w.keys(), step
        assert g == pytest.approx(w, rel=1e-5), f"step {step}"


if __name__ == "__main__" and "--write" in sys.argv:
    import tempfile

    GOLDEN.write_text(json.dumps(fingerprints(), indent=1, sort_keys=True) + "\n")
    with tempfile.TemporaryDirectory() as tmp:
        GOLDEN_MODEL.write_text(json.dumps({w: model_fingerprint(w, Path(tmp) / w) for w in WORLDS},
                                           indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN} and {GOLDEN_MODEL}")
