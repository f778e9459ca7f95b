"""Latency of one closed-loop replan, per row of the paper's inference-speed table.

    python -m deepsight.bench.latency [--repeats 20] [--warmup 2] [--threads 1]
        [--cot-rate R | --eval-dir DIR] [--cot-tokens 17]
        [--model tiny|qwen2_5_vl_3b] [--device cpu|cuda] [--dtype float32|bfloat16]
        [--set KEY=VALUE ...] [--json OUT]

One replan is what `deepsight.drive.agent.DeepSightAgent` does every 0.5 s: the frozen
vision tower on the 6 new camera images (the 4 history images are earlier replans' front
images, already encoded), one prefill over the whole prompt with the cached image
embeddings, greedy grammar-constrained decoding with the KV cache, then one step of the
trajectory follower (`TrajectoryFollower.control`). Each part is timed on its own; the
median over `--repeats` replans is reported, after `--warmup` untimed ones. The rows:

    baseline     no world model, no CoT (the plain VLM; the paper's Qwen2.5-VL row)
    wm_no_cot    world queries, no CoT span (paper: +3.57 %)
    full_never   world queries + CoT span, CoT forced off (`<|cot_none|>`)
    full_always  the same model, CoT forced on with a body of exactly --cot-tokens tokens
    adaptive     (1 - r) * full_never + r * full_always, r the closed-loop CoT trigger rate
                 (--cot-rate, or agent.cot_trigger_rate of DIR/metrics.json); paper: +7.69 %
    vae_five     FSDrive-style VQ codes, 5 frames x 64 codes decoded one by one before the
                 trajectory, CoT forced off (the paper's FSDrive row has no CoT): +60.71 %

Reading of the paper's "+7.69 (+4.12)": its text says "the average inference latency
increases by only 4.12 %" thanks to the conditional CoT, and compares FSDrive's +60.71 %
with DeepSight's +7.69 %; 7.69 = 3.57 + 4.12 exactly. So +7.69 % is the full model with
adaptive CoT against the baseline, and +4.12 % the adaptive CoT's share on top of the
world model; the table prints the latter in the "+CoT %" column ((row - wm_no_cot) in
% of the baseline). The paper gives no figure for CoT on every frame (full_always).

The models are built from `deepsight.bench.train.ROWS` with random weights (no download;
for qwen2_5_vl_3b the paper's architecture, `pretrained=None`, meant for `--device cuda
--dtype bfloat16`), all in this process and timed round-robin, so that load drifting on a
shared machine hits every row alike; the inputs are the same seeded synthetic sample
(`deepsight.bench.train.samples`). Added time is in % of the baseline's total, measured in
the same process. Figures are wall-clock on the given device and threads; the tiny model's
are about the ratios of the parts, not the paper's absolute numbers.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from deepsight.bench.train import COT, ROWS, _sync, samples
from deepsight.model.config import DeepSightConfig, ModelConfig
from deepsight.model.deepsight import DeepSightModel
from deepsight.model.processor import ModelBatch
from deepsight.sim.controller import TrajectoryFollower
from deepsight.sim.state import Trajectory

# measured row -> (ROWS key: world spec and cot flag, force_cot for predict)
MEASURED: dict[str, tuple[str, bool | None]] = {
    "baseline": ("baseline", None),  # cot off: the prompt ends at <|traj_start|>, nothing to force
    "wm_no_cot": ("wm_no_cot", None),
    "full_never": ("full", False),
    "full_always": ("full", True),
    "vae_five": ("vae_five", False),  # the FSDrive row: world codes, no CoT
}
ORDER = ["baseline", "wm_no_cot", "full_never", "full_always", "adaptive", "vae_five"]
# the paper's "Add. Time %" (tab:closed_loop_ablationspeed) per row; see the module docstring
PAPER_ADDED = {"baseline": 0.0, "wm_no_cot": 3.57, "adaptive": 7.69, "vae_five": 60.71}
PAPER_COT_SHARE = 4.12  # adaptive - wm_no_cot, in % of the baseline
COT_ROWS = ("full_never", "full_always", "adaptive")  # rows with a CoT span: "+CoT %" applies
PARTS = ("vision_ms", "prefill_ms", "decode_ms", "decode_steps", "follower_ms", "total_ms")
NO_RATE = "adaptive: needs --cot-rate or --eval-dir"
VISION_IMAGES = 6  # the surround cameras: a replan's only images not encoded at earlier replans
# conf/model/qwen2_5_vl_3b.yaml's inference-relevant settings, random weights
QWEN_3B = {"backbone": "qwen2_5_vl_3b", "pretrained": None, "ego_embedding": False, "vision_seed": 0,
           "image_height": 252, "image_width": 448}
OWN_FLAGS = {"backbone", "dtype", "cot", "max_cot_tokens", "pretrained"}  # set by the bench itself


# -- configuration ---------------------------------------------------------------------
def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring); errors exit through argparse."""
    ap = argparse.ArgumentParser(prog="python -m deepsight.bench.latency", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=20, help="timed replans per row (median reported)")
    ap.add_argument("--warmup", type=int, default=2, help="untimed replans per row first")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch CPU threads (default 1, as the closed-loop agent runs); 0 = torch's default")
    rate = ap.add_mutually_exclusive_group()
    rate.add_argument("--cot-rate", type=float, default=None, help="closed-loop CoT trigger rate r in [0, 1]")
    rate.add_argument("--eval-dir", type=Path, default=None,
                      help="an evaluation folder: r = agent.cot_trigger_rate of its metrics.json")
    ap.add_argument("--cot-tokens", type=int, default=17,
                    help="CoT body length of full_always (default 17: the tiny model's mean training CoT)")
    ap.add_argument("--model", choices=["tiny", "qwen2_5_vl_3b"], default="tiny")
    ap.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    ap.add_argument("--dtype", choices=["float32", "bfloat16"], default="float32")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="a ModelConfig field, e.g. tiny_hidden=64 or image_height=56 (repeatable)")
    ap.add_argument("--json", type=Path, default=None, help="write every figure to this file")
    a = ap.parse_args(argv)
    if a.repeats < 1 or a.warmup < 0 or a.cot_tokens < 1 or a.threads < 0:
        ap.error("--repeats and --cot-tokens must be >= 1, --warmup and --threads >= 0")
    if a.cot_rate is not None and not 0.0 <= a.cot_rate <= 1.0:
        ap.error(f"--cot-rate {a.cot_rate}: must lie in [0, 1]")
    try:
        a.model_kwargs = model_kwargs(a.model, a.dtype, a.overrides)
    except ValueError as e:
        ap.error(str(e))
    return a


def model_kwargs(model: str, dtype: str, overrides: list[str]) -> dict[str, Any]:
    """ModelConfig fields of every row (cot and max_cot_tokens come per row): the backbone,
    dtype and the `--set KEY=VALUE` overrides, each cast to its field's type."""
    kw: dict[str, Any] = dict(QWEN_3B) if model == "qwen2_5_vl_3b" else {"backbone": "tiny"}
    kw["dtype"] = dtype
    defaults = {f.name: f.default for f in dataclasses.fields(ModelConfig)}
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or key not in defaults:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE with KEY a ModelConfig field")
        if key in OWN_FLAGS:
            raise ValueError(f"--set {key}: use the bench's own flags (--model, --dtype, --cot-tokens)")
        kw[key] = _cast(defaults[key], value)
    ModelConfig(**kw)  # fail here, before any model is built, on a bad combination
    return kw


def _cast(default: Any, value: str) -> Any:
    if isinstance(default, bool):
        if value.lower() not in ("true", "false"):
            raise ValueError(f"--set: {value!r} is not true/false")
        return value.lower() == "true"
    if default is None:
        return None if value.lower() in ("none", "null") else value
    return type(default)(value)


def cot_rate_from_eval(eval_dir: Path) -> float:
    """agent.cot_trigger_rate of an evaluation's metrics.json (`deepsight.evaluate`)."""
    f = Path(eval_dir) / "metrics.json"
    if not f.is_file():
        raise ValueError(f"--eval-dir {eval_dir}: no metrics.json")
    rate = (json.loads(f.read_text()).get("agent") or {}).get("cot_trigger_rate")
    if rate is None:  # privileged agents and runs without replans have no rate
        raise ValueError(f"{f}: no agent.cot_trigger_rate (a model agent's evaluation has one)")
    return float(rate)


# -- one replan ------------------------------------------------------------------------
def build_model(key: str, kwargs: dict[str, Any], cot_tokens: int, device: torch.device) -> DeepSightModel:
    """The model of ROWS[key] with random weights, CoT capped at `cot_tokens` body tokens."""
    world, cot = ROWS[key]
    torch.manual_seed(0)
    cfg = DeepSightConfig(model=ModelConfig(cot=cot, max_cot_tokens=cot_tokens, **kwargs), world=world)
    model = DeepSightModel.from_config(cfg, extra_texts=[COT]).to(device).eval()
    if device.type == "cuda":
        # predict() reads its prefill clock without a sync, so the prefill's queued kernels
        # would be billed to the first decode step: wrap this instance's _prefill to wait
        prefill = model._prefill

        def synced(*args: Any, **kw: Any) -> Any:
            out = prefill(*args, **kw)
            _sync(device)
            return out

        model._prefill = synced  # type: ignore[method-assign]
    return model


class Replan:
    """One row: a model, its prompt batch with cached image embeddings, the 6 new camera
    images as tower input, and a follower; `run()` times one replan's parts."""

    def __init__(self, name: str, model: DeepSightModel, force_cot: bool | None, cot_tokens: int,
                 device: torch.device):
        self.name, self.model, self.force_cot, self.device = name, model, force_cot, device
        self.cot_tokens = cot_tokens
        proc = model.make_processor()
        s = samples(model.cfg, 1, seed=0)[0]  # seeded: every row sees the same images and ego state
        m = model.cfg.model
        pix, grid = proc.image_patches(s["images"])
        self.pixels, self.grid = pix.to(device), grid.to(device)
        if len(s["images"]) != VISION_IMAGES:
            raise ValueError(f"synthetic sample has {len(s['images'])} camera images, expected {VISION_IMAGES}")
        with torch.no_grad():  # what the cache hands the prefill: every image's tower output, float16-rounded
            allp, allg = proc.image_patches(np.concatenate([s["images"], s["history"][: m.history_frames]]))
            embeds = model.encode_images(allp.to(device), allg.to(device))
        cached = {k: v for k, v in s.items() if k not in ("images", "history")}
        cached["image_embeds"] = embeds.to(torch.float16).float().cpu()
        self.batch: ModelBatch = proc([cached], targets=False).to(device)
        self.speed = float(s["speed"])
        self.follower = TrajectoryFollower()
        if force_cot:
            # With random weights the constrained CoT body may pick </think> at any step; the
            # row must cost exactly `cot_tokens` body tokens, so </think> is disallowed in the
            # body and the grammar closes the CoT by force at max_cot_tokens (one step, as a
            # model-chosen </think> would be). full_never shares the model but never reaches
            # the body, so the change cannot affect it.
            model._grammar_masks()["cot_body"][model.ids.think_end] = False
        self.cot_body: int | None = None

    @torch.no_grad()
    def run(self) -> dict[str, float]:
        """Seconds of each part of one replan, and the decode steps."""
        dev = self.device
        _sync(dev)
        t0 = time.perf_counter()
        self.model.encode_images(self.pixels, self.grid)
        _sync(dev)
        t1 = time.perf_counter()
        timing: dict[str, float] = {}
        pred = self.model.predict(self.batch, constrained=True, timing=timing, force_cot=self.force_cot)[0]
        _sync(dev)
        t2 = time.perf_counter()
        self.follower.control(Trajectory(pred.waypoints, self.model.cfg.actions.dt), self.speed)
        t3 = time.perf_counter()
        self.cot_body = self._cot_body(pred.tokens)
        if self.force_cot and self.cot_body != self.cot_tokens:  # the row would not cost what it says
            raise RuntimeError(f"{self.name}: CoT body of {self.cot_body} tokens, expected {self.cot_tokens}")
        return {"vision": t1 - t0, "prefill": timing["prefill"], "decode": timing["decode"],
                "decode_steps": timing["decode_steps"], "follower": t3 - t2, "total": t3 - t0}

    def _cot_body(self, tokens: list[int]) -> int | None:
        ids = self.model.ids
        if ids.think_start not in tokens:
            return None
        start = tokens.index(ids.think_start)
        return tokens.index(ids.think_end, start) - start - 1


def measure(replans: list[Replan], repeats: int, warmup: int,
            progress: Callable[[str], None] | None = None) -> dict[str, dict[str, float]]:
    """Medians (ms) of each part over `repeats` replans per row, rows taken in turn."""
    for _ in range(warmup):  # allocators, kernels, oneDNN/cuBLAS plans
        for r in replans:
            r.run()
    runs: dict[str, list[dict[str, float]]] = {r.name: [] for r in replans}
    gc.disable()  # keep cyclic-GC pauses (from the decode loop's garbage) out of the timed replans
    try:
        for k in range(repeats):
            for r in replans:
                runs[r.name].append(r.run())
            if progress and (k + 1) % max(1, repeats // 4) == 0:
                progress(f"  {k + 1}/{repeats} replans per row")
    finally:
        gc.enable()
    out = {}
    for name, rs in runs.items():
        def med(key: str, rs: list[dict[str, float]] = rs) -> float:
            return float(statistics.median(x[key] for x in rs))

        # total: the median of per-replan totals (the parts' medians need not add up to it)
        out[name] = {"vision_ms": 1e3 * med("vision"), "prefill_ms": 1e3 * med("prefill"),
                     "decode_ms": 1e3 * med("decode"), "decode_steps": med("decode_steps"),
                     "follower_ms": 1e3 * med("follower"), "total_ms": 1e3 * med("total")}
    for r in replans:
        if r.cot_body is not None:  # as generated (run() checks it equals --cot-tokens)
            out[r.name]["cot_body_tokens"] = r.cot_body
    return out


# -- the table -------------------------------------------------------------------------
def summarize(measured: dict[str, dict[str, float]], rate: float | None) -> dict[str, dict[str, Any]]:
    """Every row of ORDER: the measured ones, adaptive mixed from full_never / full_always
    at `rate` (not computed without one), added time and +CoT share in % of the baseline's
    total, and the paper's figures."""
    rows: dict[str, dict[str, Any]] = {n: {**measured[n], "computed": True} for n in MEASURED}
    if rate is None:
        rows["adaptive"] = {"computed": False, "reason": NO_RATE}
    else:
        never, always = measured["full_never"], measured["full_always"]
        rows["adaptive"] = {k: (1 - rate) * never[k] + rate * always[k] for k in PARTS}
        rows["adaptive"].update(computed=True, cot_rate=rate)
    base, wm = measured["baseline"]["total_ms"], measured["wm_no_cot"]["total_ms"]
    for name in ORDER:
        r = rows[name]
        r["paper_added_pct"] = PAPER_ADDED.get(name)
        r["paper_cot_pct"] = PAPER_COT_SHARE if name == "adaptive" else None
        if r["computed"]:
            r["added_pct"] = 100 * (r["total_ms"] - base) / base
            r["cot_pct"] = 100 * (r["total_ms"] - wm) / base if name in COT_ROWS else None
    return {n: rows[n] for n in ORDER}


def format_table(rows: dict[str, dict[str, Any]], setup: str) -> str:
    def pct(v: float | None) -> str:
        return "-" if v is None else f"{v:+.2f}"

    head = (f"{'row':12s} {'vision':>8s} {'prefill':>8s} {'decode':>8s} {'(steps)':>7s} {'follower':>8s} "
            f"{'total ms':>9s} {'added %':>8s} {'+CoT %':>7s}   paper: added % (+CoT %)")
    lines = [setup, head]
    for name, r in rows.items():
        paper = pct(r["paper_added_pct"]) if r["paper_added_pct"] is not None else "-"
        if name == "baseline":
            paper = "0"
        if r["paper_cot_pct"] is not None:
            paper += f" ({pct(r['paper_cot_pct'])})"
        if not r["computed"]:
            lines.append(f"{name:12s} {'not computed: ' + r['reason']:80s}   {paper}")
            continue
        lines.append(f"{name:12s} {r['vision_ms']:8.2f} {r['prefill_ms']:8.2f} {r['decode_ms']:8.2f} "
                     f"{r['decode_steps']:7.1f} {r['follower_ms']:8.3f} {r['total_ms']:9.2f} "
                     f"{pct(r['added_pct']):>8s} {pct(r['cot_pct']):>7s}   {paper}")
    lines.append("added % = (total - baseline total) / baseline total; +CoT % = (total - wm_no_cot total) / "
                 "baseline total. Paper: tab:closed_loop_ablationspeed, +7.69 (+4.12) on the adaptive row "
                 "(7.69 = 3.57 + 4.12); no paper figure for CoT on every frame.")
    return "\n".join(lines)


def _rate(a: argparse.Namespace) -> tuple[float | None, str | None]:
    """The adaptive row's CoT rate and where it came from (--cot-rate or --eval-dir)."""
    if a.eval_dir is None:
        return a.cot_rate, "--cot-rate" if a.cot_rate is not None else None
    try:
        return cot_rate_from_eval(a.eval_dir), str(a.eval_dir / "metrics.json")
    except ValueError as e:
        raise SystemExit(str(e)) from e


def inputs(argv: list[str]) -> dict[str, Any]:
    """What a measurement depends on besides its arguments: the CoT rate, which an
    --eval-dir's metrics.json changes when that run is evaluated again (the sweep measures
    again when this differs from its record's)."""
    rate, source = _rate(parse_args(argv))
    return {"cot_rate": rate, "cot_rate_source": source}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the bench, print the table, write --json; returns what --json writes."""
    a = parse_args(argv)
    if a.device == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: torch.cuda.is_available() is False")
    rate, source = _rate(a)
    if a.threads:
        torch.set_num_threads(a.threads)
    device = torch.device(a.device)
    t_start = time.perf_counter()
    models: dict[str, DeepSightModel] = {}
    replans = []
    for name, (key, force) in MEASURED.items():
        if key not in models:  # full_never and full_always share one model
            models[key] = build_model(key, a.model_kwargs, a.cot_tokens, device)
        replans.append(Replan(name, models[key], force, a.cot_tokens, device))
    measured = measure(replans, a.repeats, a.warmup, progress=lambda s: print(s, flush=True))
    rows = summarize(measured, rate)
    m = models["full"].cfg.model
    size = (f"hidden {m.tiny_hidden}, {m.tiny_layers} layers, vision {m.tiny_vision_hidden} x "
            f"{m.tiny_vision_layers}" if m.backbone == "tiny" else "3B architecture, random weights")
    dev = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    setup = {"device": dev, "threads": torch.get_num_threads(), "model": a.model, "model_size": size,
             "dtype": a.dtype, "attn_implementation": m.attn_implementation,
             "images": f"{m.image_height}x{m.image_width}", "repeats": a.repeats, "warmup": a.warmup,
             "cot_tokens": a.cot_tokens, "cot_rate": rate, "cot_rate_source": source,
             "torch": torch.__version__, "overrides": a.overrides,
             "params": {k: v.count_parameters()["total"] for k, v in models.items()},
             "wall_s": time.perf_counter() - t_start}
    line = (f"one replan on {dev} ({setup['threads']} threads), model {a.model} ({size}), {a.dtype}, "
            f"{m.attn_implementation}, images {setup['images']}, median of {a.repeats} after {a.warmup} "
            f"warm-up; vision = tower on {VISION_IMAGES} new images; full_always CoT body "
            f"{measured['full_always']['cot_body_tokens']} tokens generated (--cot-tokens {a.cot_tokens}); "
            + (f"CoT rate {rate:.3f} ({source})" if rate is not None else NO_RATE))
    print(format_table(rows, line))
    out = {"setup": setup, "rows": rows, "measured": measured}
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(out, indent=2))
    return out


def _entry() -> None:  # the console script: the table is printed, the dict is not an exit code
    main()


if __name__ == "__main__":
    _entry()
