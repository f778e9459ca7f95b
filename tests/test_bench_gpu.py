"""The GPU benchmark (deepsight.bench.gpu) runs end to end on the CPU with the tiny model:
training figures whose FLOPs and MFU follow the stated formula, then the latency table."""

from __future__ import annotations

import json

import pytest

from deepsight.bench import gpu
from deepsight.bench.train import Result
from tests.test_bench_latency import SETS

pytestmark = pytest.mark.usefixtures("single_thread")


def test_step_flops_is_the_stated_formula():
    r = Result("x", 1.0, 1.0, {"total": 3}, {"llm": 10, "lm_head": 0, "world": 2, "vision": 5},
               text_layers=2, hidden=4, vision_patches=7)
    # 6 N T + 12 L h S T + 2 N_vision P, for a batch of 2
    assert gpu.step_flops(r, 2) == 6 * 12 * 3 * 2 + 12 * 2 * 4 * 3 * 3 * 2 + 2 * 5 * 7 * 2


def test_peaks_by_card_name():
    assert gpu.peak_tflops("NVIDIA H100 80GB HBM3") == 989.4
    assert gpu.peak_tflops("NVIDIA H100 PCIe") == 756.0
    assert gpu.peak_tflops("NVIDIA H200") == 989.4
    assert gpu.peak_tflops("Some Card") is None


def test_tiny_run_on_cpu(tmp_path, capsys):
    out = tmp_path / "gpu.json"
    ret = gpu.main(["--model", "tiny", "--device", "cpu", "--dtype", "float32", "--batch", "2", "--steps", "1",
                    "--rows", "full,baseline", "--latency-repeats", "1", "--cot-rate", "0.2",
                    "--peak-tflops", "1.0", "--json", str(out), *SETS])
    printed = capsys.readouterr().out
    data = json.loads(out.read_text())
    assert [r["row"] for r in data["training"]] == ["full", "baseline"]
    for r in data["training"]:
        assert r["samples_per_s"] > 0 and r["tokens_per_sample"] > 0
        assert r["tokens_per_s"] == pytest.approx(r["samples_per_s"] * r["tokens_per_sample"])
        assert r["achieved_tflops"] == pytest.approx(r["step_tflop"] / r["step_s"])
        assert r["mfu"] == pytest.approx(r["achieved_tflops"] / 1.0)
        assert r["vision_patches_per_sample"] == 0  # the tiny model trains on cached tower outputs
    full, base = data["training"]
    assert full["tokens_per_sample"] > base["tokens_per_sample"]  # world queries and the CoT span
    assert data["latency"]["rows"]["adaptive"]["computed"] and ret["device"] == "cpu"
    assert "MFU against 1.0 TFLOP/s" in printed and "one replan on cpu" in printed


def test_no_peak_no_mfu_and_no_cuda_is_named(capsys):
    a = gpu.parse_args(["--model", "tiny", "--device", "cpu", "--dtype", "float32", "--batch", "1", "--steps", "1",
                        "--rows", "baseline", *SETS])
    rows = gpu.training_rows(a, gpu.torch.device("cpu"), None)
    assert rows[0]["mfu"] is None
    assert "MFU not computed: why" in gpu.format_training(rows, "setup", None, "why")
    with pytest.raises(SystemExit):
        gpu.parse_args(["--rows", "nope"])
    assert "--rows 'nope': unknown ['nope']" in capsys.readouterr().err
    if not gpu.torch.cuda.is_available():
        with pytest.raises(SystemExit, match="torch.cuda.is_available"):
            gpu.main(["--model", "tiny", "--device", "cuda"])


def test_defaults_are_the_3b_training_config():
    a = gpu.parse_args([])
    assert (a.model, a.device, a.dtype) == ("qwen2_5_vl_3b", "cuda", "bfloat16")
    kw = a.model_kwargs
    assert kw["backbone"] == "qwen2_5_vl_3b" and kw["gradient_checkpointing"] and not kw["cache_vision"]
