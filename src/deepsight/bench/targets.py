"""World-target cache benchmark: one pass over N samples with a cold cache, then with a warm one.

    python -m deepsight.bench.targets [--world dinov3|vae] [--samples 400] [--clips DIR]
                                      [--view bev|front] [--source rgb_top_down|bev_semantic]
                                      [--frames 5] [--trained] [HYDRA_OVERRIDE ...]

A pass = `WorldTargets.prepare(index)` then `get` for every sample, as an epoch's data loading
does. Cold: an empty cache folder (every target is encoded). Warm: a new `WorldTargets` on the
same folder (what the next epoch or the next run sees). Prints both times and their ratio.
Without --clips the embedded world collects 60-frame clips of training routes into a temp
folder (`deepsight.sim.collect`, the expert driving; not timed). The
encoder has random weights unless --trained (the cost of a pass does not depend on the
weights; --trained builds the cached pretrained one, pretraining it if needed).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from deepsight.data.clips import find_clips
from deepsight.targets import build_target_encoder, world_target_config
from deepsight.targets.cache import WorldTargets
from deepsight.targets.dinov3 import DinoV3Target
from deepsight.targets.vqvae import VQVAE, VQVAETarget

CONF = Path(__file__).resolve().parents[3] / "conf"


class CountingEncoder:
    """Wraps a target encoder and counts `encode` calls and images (benchmark and tests)."""

    def __init__(self, encoder: Any):
        self.inner = encoder
        self.calls = 0
        self.images = 0

    def __getattr__(self, name: str) -> Any:  # kind, tokens_per_frame, fingerprint, ...
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def encode(self, images: np.ndarray) -> torch.Tensor:
        self.calls += 1
        self.images += len(images)
        return self.inner.encode(images)


@dataclass
class PassTime:
    seconds: float
    encode_calls: int
    images_encoded: int


@dataclass
class BenchResult:
    samples: int
    clips: int
    cold: PassTime
    warm: PassTime

    @property
    def ratio(self) -> float:
        return self.cold.seconds / max(self.warm.seconds, 1e-9)

    def __str__(self) -> str:
        per = 1000 / self.samples
        return "\n".join([
            f"world-target pass over {self.samples} samples in {self.clips} clips",
            f"  cold cache: {self.cold.seconds:8.3f} s ({self.cold.seconds * per:7.3f} ms/sample, "
            f"{self.cold.encode_calls} encode calls, {self.cold.images_encoded} images)",
            f"  warm cache: {self.warm.seconds:8.3f} s ({self.warm.seconds * per:7.3f} ms/sample, "
            f"{self.warm.encode_calls} encode calls, {self.warm.images_encoded} images)",
            f"  cold / warm = {self.ratio:.1f}x"])


def world_config(overrides: list[str]) -> Any:
    """The `world` node of conf/pretrain.yaml with Hydra overrides (e.g. world=vae)."""
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            return compose(config_name="pretrain", overrides=overrides).world
    finally:
        GlobalHydra.instance().clear()


def random_encoder(spec: Any) -> Any:
    enc = spec.encoder
    if spec.mode == "features":
        return DinoV3Target.from_config(enc)
    torch.manual_seed(enc.pretrain.seed)
    return VQVAETarget(VQVAE(enc), enc.batch_size, source="random init", device=enc.device)


def timed_pass(encoder: CountingEncoder, spec: Any, cache_dir: Path, index: list[tuple[Path, int]]) -> PassTime:
    calls, images = encoder.calls, encoder.images
    t0 = time.perf_counter()
    targets = WorldTargets(encoder, spec.view, cache_dir)
    targets.prepare(index, progress=False)
    for clip, frame in index:
        targets.get(clip, frame)
    return PassTime(time.perf_counter() - t0, encoder.calls - calls, encoder.images - images)


def run(world_cfg: Any, samples: int, clips_dir: Path | None = None, trained: bool = False,
        workdir: Path | None = None) -> BenchResult:
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        tmp = Path(tmp)
        spec = world_target_config(world_cfg)
        if spec.mode == "none":
            raise SystemExit("world=none has no targets to benchmark")
        if clips_dir is None:  # embedded-world clips, 60 frames each: 40 samples with 2 s of future
            from deepsight.sim.collect import collect_clips

            clips_dir = tmp / "clips"
            collect_clips(out=str(clips_dir), routes="train", max_routes=max(1, -(-samples // 40)), max_steps=60,
                          workers=1)
        clips = find_clips(clips_dir, cameras=(spec.view.camera,)).clips
        horizon = spec.view.offsets[-1]
        index = [(c.path, t) for c in clips for t in range(c.frames - horizon)][:samples]
        if not index:
            raise SystemExit(f"{clips_dir}: no samples with {horizon / 10:.1f} s of future")
        encoder = CountingEncoder(build_target_encoder(spec) if trained else random_encoder(spec))
        encoder.fingerprint()  # hashing the weights is a one-off: not part of a pass
        cold = timed_pass(encoder, spec, tmp / "cache", index)
        warm = timed_pass(encoder, spec, tmp / "cache", index)
        return BenchResult(len(index), len({c for c, _ in index}), cold, warm)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--world", default="dinov3", choices=["dinov3", "vae"])
    ap.add_argument("--samples", type=int, default=400)
    ap.add_argument("--clips", type=Path, default=None, help="a folder of clips (default: embedded-world clips)")
    ap.add_argument("--view", default=None, choices=["bev", "front"])
    ap.add_argument("--source", default=None, choices=["rgb_top_down", "bev_semantic"])
    ap.add_argument("--frames", type=int, default=None)
    ap.add_argument("--trained", action="store_true", help="the cached pretrained encoder, not random weights")
    ap.add_argument("overrides", nargs="*", help="more Hydra overrides, e.g. world.encoder.hidden_size=1024")
    a = ap.parse_args(argv)
    overrides = [f"world={a.world}"] + [f"world.{k}={v}" for k, v in
                                        (("view", a.view), ("source", a.source), ("frames", a.frames)) if v is not None]
    overrides += a.overrides
    torch.set_num_threads(min(torch.get_num_threads(), 2))
    print(run(world_config(overrides), a.samples, a.clips, a.trained))


if __name__ == "__main__":
    main()
