"""Training throughput of the tiny model: samples/s, peak memory, tokens per sample.

    python -m deepsight.bench.train [--batch 8] [--steps 6] [--threads N] [--ablations full,baseline,vae_five]

Every configuration runs in this process on the same synthetic batches (throughput does
not depend on image content), forward + backward + optimizer step, after one warm-up
step. The baseline is the first ablation with the vision tower recomputed each step (what
an uncached run pays); the others read cached tower outputs, as `python -m
deepsight.train` does. Ratios are against that baseline, measured in the same process.
"""

from __future__ import annotations

import argparse
import resource
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from deepsight.model.config import DeepSightConfig, ModelConfig, WorldSpec
from deepsight.model.deepsight import DeepSightModel
from deepsight.model.world_objective import world_objective

# world spec and CoT of the paper rows benchmarked (T, D of the embedded target encoders)
ROWS = {
    "full": (WorldSpec("features", 5, 17, dim=128), True),
    "wm_no_cot": (WorldSpec("features", 5, 17, dim=128), False),
    "dino_one": (WorldSpec("features", 1, 17, dim=128), True),
    "vae_five": (WorldSpec("codes", 5, 64, codebook_size=256), True),
    "baseline": (WorldSpec("none"), False),
}
COT = "An emergency vehicle is approaching from behind; move aside and let it pass."


@dataclass
class Result:
    name: str
    samples_per_s: float
    step_s: float
    tokens: dict[str, int]  # per sample, by component (processor.token_budget)
    params: dict[str, int] = field(default_factory=dict)  # DeepSightModel.count_parameters
    text_layers: int = 0  # the LLM's decoder layers and width (attention FLOPs)
    hidden: int = 0
    vision_patches: int = 0  # per sample, through the tower each step (0: cached outputs)


def samples(cfg: DeepSightConfig, n: int, seed: int = 0) -> list[dict]:
    rng = np.random.default_rng(seed)
    h, w = cfg.model.image_height, cfg.model.image_width
    out = []
    for i in range(n):
        s = {"clip": "Bench_Embedded_Route0_Weather0", "frame": 20 + i,
             "images": rng.integers(0, 256, (6, h, w, 3), dtype=np.uint8),
             "history": rng.integers(0, 256, (4, h, w, 3), dtype=np.uint8),
             "speed": 6.0, "acceleration": np.zeros(2, np.float32),
             "target_point": np.array([25.0, 1.0], np.float32), "command": 4,
             "waypoints": np.array([[3, 0], [6, 0.2], [9, 0.5], [12, 1.0]], np.float32),
             "past_waypoints": -np.array([[3, 0], [6, 0], [9, 0], [12, 0]], np.float32),
             "cot": COT if i % 4 == 0 else None}  # ~25% complex frames, as annotated clips show
        target = world_objective(cfg.world).fake_target(random=True)
        if target is not None:
            s["world_target"] = target
        out.append(s)
    return out


def measure(name: str, world: WorldSpec, cot: bool, batch: int, steps: int, cached: bool,
            model_kwargs: dict[str, Any] | None = None, device: torch.device | None = None,
            autocast: torch.dtype | None = None) -> Result:
    """Median time of one training step (forward + backward + AdamW) over `steps` after a
    warm-up step, on `device` (CPU by default) with the model `model_kwargs` gives
    (ModelConfig fields; default the tiny model) and, with `autocast`, mixed precision as
    Lightning's bf16-mixed runs it."""
    device = device or torch.device("cpu")
    torch.manual_seed(0)
    cfg = DeepSightConfig(model=ModelConfig(cot=cot, **(model_kwargs or {})), world=world)
    model = DeepSightModel.from_config(cfg, extra_texts=[COT]).to(device)
    proc = model.make_processor()
    batches = [proc(samples(model.cfg, batch, seed=k)).to(device) for k in range(steps + 1)]
    patches = 0 if cached else int(batches[0].pixel_values.shape[0]) // batch
    if cached:  # what the vision-feature cache hands the processor
        with torch.no_grad():
            for b in batches:
                b.image_embeds = model.encode_images(b.pixel_values, b.image_grid_thw)
                b.pixel_values = None
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4)
    model.train()
    times = []
    for k, b in enumerate(batches):
        _sync(device)
        t = time.perf_counter()
        with torch.autocast(device.type, dtype=autocast) if autocast is not None else nullcontext():
            loss = model(b).loss
        loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)
        _sync(device)
        if k:  # the first step warms up allocators and kernels
            times.append(time.perf_counter() - t)
    step = float(np.median(times))
    text = model.vlm.config.text_config
    return Result(name, batch / step, step, proc.token_budget(samples(model.cfg, 1)[0]), model.count_parameters(),
                  int(text.num_hidden_layers), int(text.hidden_size), patches)


def _sync(device: torch.device) -> None:
    """CUDA runs asynchronously: wait for its kernels before reading the clock."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m deepsight.bench.train", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--steps", type=int, default=6, help="timed steps per configuration (median reported)")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ap.add_argument("--ablations", default="full,baseline,vae_five", help=f"comma list of {sorted(ROWS)}")
    a = ap.parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    names = a.ablations.split(",")
    unknown = [n for n in names if n not in ROWS]
    if unknown:
        ap.error(f"unknown ablations {unknown}; known: {sorted(ROWS)}")
    runs = [measure(f"{names[0]} (vision recomputed)", *ROWS[names[0]], a.batch, a.steps, cached=False)]
    runs += [measure(n, *ROWS[n], a.batch, a.steps, cached=True) for n in names]
    base = runs[0].samples_per_s
    print(f"tiny model, batch {a.batch}, {torch.get_num_threads()} threads, median of {a.steps} steps "
          "(forward + backward + AdamW)")
    print(f"{'configuration':34s} {'samples/s':>9s} {'step s':>7s} {'x base':>7s}  tokens/sample "
          "(vision, world, cot, trajectory, text = total)")
    for r in runs:
        t = r.tokens
        print(f"{r.name:34s} {r.samples_per_s:9.2f} {r.step_s:7.3f} {r.samples_per_s / base:7.2f}  "
              f"{t['vision']}, {t['world']}, {t['cot']}, {t['trajectory']}, {t['text']} = {t['total']}")
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak resident memory of this process: {peak_mb:.0f} MB")


if __name__ == "__main__":
    main()
