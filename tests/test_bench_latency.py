"""The replan latency bench (deepsight.bench.latency): one tiny run gives every row positive
timings and the decode steps each row's grammar implies; adaptive is a mix of CoT never /
always and is not computed without a rate; the 3B arguments parse without building it."""

from __future__ import annotations

import json

import pytest

from deepsight.bench import latency
from deepsight.bench.train import ROWS

pytestmark = pytest.mark.usefixtures("single_thread")

# a backbone small enough for the 320 code decode steps of vae_five to take about a second
TINY = ["tiny_hidden=64", "tiny_layers=1", "tiny_intermediate=128", "tiny_vision_hidden=32",
        "tiny_vision_layers=1", "tiny_vision_heads=2", "tiny_vision_intermediate=64",
        "image_height=56", "image_width=84"]
SETS = [x for kv in TINY for x in ("--set", kv)]


def test_tiny_run(tmp_path, capsys):
    out = tmp_path / "latency.json"
    ret = latency.main(["--repeats", "2", "--warmup", "0", "--threads", "1", "--cot-rate", "0.25",
                        "--cot-tokens", "5", "--json", str(out), *SETS])
    printed = capsys.readouterr().out
    data = json.loads(out.read_text())
    assert data["rows"] == json.loads(json.dumps(ret["rows"]))
    rows = data["rows"]
    assert list(rows) == latency.ORDER and all(r["computed"] for r in rows.values())
    for name, r in rows.items():
        for part in ("vision_ms", "prefill_ms", "decode_ms", "follower_ms", "total_ms", "decode_steps"):
            assert r[part] > 0, (name, part)
    never, always, vae = rows["full_never"], rows["full_always"], rows["vae_five"]
    # CoT forced on: <think> and exactly --cot-tokens body tokens (the forced </think> and
    # <|traj_start|> ride in the last body token's step, as <|traj_start|> does after <|cot_none|>)
    assert always["decode_steps"] == never["decode_steps"] + 5
    assert data["measured"]["full_always"]["cot_body_tokens"] == 5
    world = ROWS["vae_five"][0]
    assert vae["decode_steps"] >= never["decode_steps"] + world.frames * world.tokens_per_frame - 1  # last code + forced markers: one step
    lo, hi = sorted((never["total_ms"], always["total_ms"]))
    assert lo <= rows["adaptive"]["total_ms"] <= hi
    assert rows["adaptive"]["decode_steps"] == pytest.approx(0.75 * never["decode_steps"]
                                                             + 0.25 * always["decode_steps"])
    assert rows["baseline"]["added_pct"] == 0
    assert rows["adaptive"]["paper_added_pct"] == 7.69 and rows["adaptive"]["paper_cot_pct"] == 4.12
    assert data["setup"]["cot_rate"] == 0.25 and data["setup"]["device"] == "cpu"
    assert "one replan on cpu (1 threads), model tiny" in printed and "+60.71" in printed

    # no rate: the same measurements, the adaptive row not computed and said so
    bare = latency.summarize(data["measured"], None)
    assert not bare["adaptive"]["computed"] and "added_pct" not in bare["adaptive"]
    table = latency.format_table(bare, "setup")
    assert "adaptive     not computed: adaptive: needs --cot-rate or --eval-dir" in table
    assert bare["full_always"]["total_ms"] == rows["full_always"]["total_ms"]


def test_rate_from_eval_dir(tmp_path):
    (tmp_path / "metrics.json").write_text(json.dumps({"agent": {"cot_trigger_rate": 0.3}}))
    assert latency.cot_rate_from_eval(tmp_path) == 0.3
    (tmp_path / "metrics.json").write_text(json.dumps({"driving_score": 1.0}))  # a privileged agent
    with pytest.raises(ValueError, match="cot_trigger_rate"):
        latency.cot_rate_from_eval(tmp_path)
    with pytest.raises(ValueError, match="no metrics.json"):
        latency.cot_rate_from_eval(tmp_path / "missing")


def test_arguments():
    a = latency.parse_args(["--model", "qwen2_5_vl_3b", "--device", "cuda", "--dtype", "bfloat16"])
    kw = a.model_kwargs  # the 3B takes the same path as tiny, only with another ModelConfig
    assert kw["backbone"] == "qwen2_5_vl_3b" and kw["pretrained"] is None and kw["dtype"] == "bfloat16"
    assert not kw["ego_embedding"] and (kw["image_height"], kw["image_width"]) == (252, 448)
    a = latency.parse_args([])
    assert (a.repeats, a.threads, a.cot_tokens, a.model, a.device, a.dtype) == (20, 1, 17, "tiny", "cpu", "float32")
    assert a.cot_rate is None and a.eval_dir is None
    assert latency.parse_args(["--set", "tiny_hidden=64"]).model_kwargs["tiny_hidden"] == 64
    for bad in (["--cot-rate", "0.2", "--eval-dir", "x"], ["--cot-rate", "1.5"], ["--set", "nope=1"],
                ["--set", "max_cot_tokens=3"], ["--set", "image_height=50"], ["--model", "7b"]):
        with pytest.raises(SystemExit):
            latency.parse_args(bad)
