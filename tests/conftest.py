"""Shared test fixtures. Tests that need ../shared (CI-only reference data) skip without it."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("DEEPSIGHT_SHARED", ROOT.parent / "shared"))

os.environ.setdefault("WANDB_MODE", "disabled")


@contextmanager
def one_thread() -> Iterator[None]:
    """Run torch on one thread: on a shared, busy 2-core machine two OpenMP threads spin
    against other jobs and small models run several times slower (measured 5-10x)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


@pytest.fixture
def single_thread() -> Iterator[None]:
    """`pytestmark = pytest.mark.usefixtures("single_thread")`: one_thread for a whole module."""
    with one_thread():
        yield


def shared_path(*parts: str) -> Path:
    """A path under ../shared, or a skip that says why it is absent."""
    p = SHARED.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"{p} is absent: the shared reference data exists only on the developers' and CI machines")
    return p

CONF = ROOT / "conf"


@pytest.fixture(scope="session")
def sim_clips(tmp_path_factory) -> Path:
    """Two short clips driven by the expert in the embedded world (real sensors, real
    Bench2Drive layout), shared by the tests that train or read clips."""
    from deepsight.sim.collect import collect

    out = tmp_path_factory.mktemp("sim") / "clips"
    summary = collect(["routes=train", "max_routes=2", "max_steps=90", "workers=1", f"out={out}"])
    assert summary.written == 2 and not summary.failed, summary
    return out
