"""Facts about a run that make its numbers traceable: git commit, Hydra choices, config."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

REPO = Path(__file__).resolve().parents[2]


def git_state(repo: Path = REPO) -> dict[str, Any]:
    """The commit the code ran at and whether the tree had uncommitted changes."""
    def run(*args: str) -> str | None:
        try:
            return subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True,
                                  timeout=10, check=True).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return None

    commit = run("rev-parse", "HEAD")
    status = run("status", "--porcelain", "--untracked-files=no")
    return {"commit": commit or "unknown", "dirty": bool(status) if status is not None else None}


def hydra_facts() -> dict[str, Any]:
    """Choices and overrides of the running Hydra job ({} outside one)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        hc = HydraConfig.get()
    except (ImportError, ValueError):
        return {}
    return {
        "choices": {k: v for k, v in OmegaConf.to_container(hc.runtime.choices).items()
                    if not k.startswith("hydra/")},
        "overrides": list(hc.overrides.task),
        "job_num": hc.job.get("num"),
        "output_dir": hc.runtime.output_dir,
    }


def run_record(cfg: DictConfig, metrics: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    """The results.json body every run writes."""
    return {
        "name": cfg.get("name"),
        "seed": cfg.get("seed"),
        "metrics": metrics,
        "git": git_state(),
        "hydra": hydra_facts(),
        "config": OmegaConf.to_container(cfg, resolve=True),
        "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        **extra,
    }
