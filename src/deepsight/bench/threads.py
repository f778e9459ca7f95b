"""How torch's CPU threads behave when other work shares the cores, measured in one command:

    python -m deepsight.bench.threads [--work train,pretrain] [--loads 0,2] [--steps 8]

For each load (that many busy processes beside the measurement, each a one-thread torch
matmul loop: what a second training, an evaluation worker or the test suite puts on the
cores) and each setting, a fresh child process times `--steps` steps of the work:
  train     the tiny model's training step, batch 8, tower outputs cached (deepsight.bench.train)
  pretrain  the embedded DINOv3 target encoder's DINO pretraining step (batch 32, multi-crop)
Settings: how long libgomp (torch's OpenMP) lets an idle thread spin at a barrier before it
sleeps (GOMP_SPINCOUNT; 300000 is libgomp's default when OMP_WAIT_POLICY is unset, 0 is
OMP_WAIT_POLICY=PASSIVE) with all cores, and the default with one thread. OpenMP reads these
when torch loads it, hence a child per setting. Ratios are against libgomp's default with all
cores (what torch does unless told) at the same load, measured in the same command.

Why it matters: a spinning thread whose partner was descheduled burns its core until the
partner runs again, so two-thread runs collapse when the cores are shared (measured here
with `--steps 6` on 2 cores, two busy processes beside it: DINO pretraining 0.08 steps/s with
the default against 1.33 on one thread; 3.87 alone). Alone, spinning is
worth 25-35 %, so the workbench keeps libgomp's default; the README gives the figures and
what to set beside other work. Parallel sweep jobs share the cores out themselves
(`deepsight.sweep.job_threads`).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import subprocess
import sys
import time

import numpy as np

WORKS = ("train", "pretrain")
# (label, GOMP_SPINCOUNT, torch threads; 0 = all cores); the first is the baseline
SETTINGS = (("libgomp default", "300000", 0), ("no spin (0)", "0", 0), ("spin 10000", "10000", 0),
            ("spin 1000", "1000", 0), ("default, 1 thread", "300000", 1))


def _busy(stop: mp.Event) -> None:  # a load process: one core of matmuls until told to stop
    import torch

    torch.set_num_threads(1)
    a = torch.randn(256, 256)
    while not stop.is_set():
        a = torch.tanh(a @ a)


def _child(work: str, steps: int) -> dict[str, float]:
    import torch

    if work == "train":
        from deepsight.bench.train import ROWS, measure

        r = measure("full", *ROWS["full"], batch=8, steps=steps, cached=True)
        return {"steps_per_s": 1.0 / r.step_s, "threads": torch.get_num_threads()}
    from deepsight.targets.dinov3 import DinoPretrainConfig, DinoV3EncoderConfig
    from deepsight.targets.pretrain_modules import DinoPretraining, fit_pretraining

    images = np.random.default_rng(0).integers(0, 256, (256, 64, 64, 3), dtype=np.uint8)
    warm = DinoPretraining(DinoV3EncoderConfig(pretrain=DinoPretrainConfig(steps=1)), images)
    fit_pretraining(warm, progress=False)
    module = DinoPretraining(DinoV3EncoderConfig(pretrain=DinoPretrainConfig(steps=steps)), images)
    t = time.perf_counter()
    fit_pretraining(module, progress=False)
    return {"steps_per_s": steps / (time.perf_counter() - t), "threads": torch.get_num_threads()}


def run_setting(work: str, spincount: str, threads: int, steps: int) -> dict[str, float]:
    """One child process with the spin count in its environment; its figures as a dict."""
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    env["GOMP_SPINCOUNT"] = spincount
    if threads:
        env["OMP_NUM_THREADS"] = str(threads)
    else:
        env.pop("OMP_NUM_THREADS", None)
    done = subprocess.run([sys.executable, "-m", "deepsight.bench.threads", "--child", work, "--steps", str(steps)],
                          env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"child {work} GOMP_SPINCOUNT={spincount} threads={threads or 'all'} failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> dict[tuple[int, str, str], float]:
    ap = argparse.ArgumentParser(prog="python -m deepsight.bench.threads", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", default="train,pretrain", help=f"comma list of {list(WORKS)}")
    ap.add_argument("--loads", default="0,2", help="comma list of busy processes beside the measurement")
    ap.add_argument("--steps", type=int, default=8, help="timed steps per setting")
    ap.add_argument("--child", choices=WORKS, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        print(json.dumps(_child(a.child, a.steps)))
        return {}
    works = a.work.split(",")
    if bad := [w for w in works if w not in WORKS]:
        ap.error(f"--work {bad}: known {list(WORKS)}")
    try:
        loads = [int(x) for x in a.loads.split(",")]
    except ValueError:
        ap.error(f"--loads {a.loads!r}: a comma list of whole numbers")
    if a.steps < 1 or min(loads) < 0:
        ap.error("--steps must be >= 1 and --loads >= 0")
    print(f"{os.cpu_count()} cores; {a.steps} timed steps per setting; load = busy one-thread processes beside it")
    print(f"{'work':9s} {'load':>4s} {'setting':>18s} {'threads':>7s} {'steps/s':>8s} {'x default':>9s}")
    out: dict[tuple[int, str, str], float] = {}
    ctx = mp.get_context("spawn")
    for load in loads:
        stop = ctx.Event()
        busy = [ctx.Process(target=_busy, args=(stop,), daemon=True) for _ in range(load)]
        for p in busy:
            p.start()
        try:
            for work in works:
                base = None
                for label, spincount, threads in SETTINGS:
                    r = run_setting(work, spincount, threads, a.steps)
                    out[(load, work, label)] = r["steps_per_s"]
                    base = base or r["steps_per_s"]
                    print(f"{work:9s} {load:4d} {label:>18s} {int(r['threads']):7d} {r['steps_per_s']:8.2f} "
                          f"{r['steps_per_s'] / base:9.2f}", flush=True)
        finally:
            stop.set()
            for p in busy:
                p.join()
    return out


if __name__ == "__main__":
    main()
