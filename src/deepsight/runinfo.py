"""Facts about a run that make its numbers traceable: git commit, Hydra choices, config,
and what a run *is*: the resolved config minus what cannot change its result (`run_config`),
with its short hash (`config_hash`), so that a finished run is reused and a run is resumed
only under the config that made it.
"""

from __future__ import annotations

import copy
import subprocess
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from deepsight.cache import stable_hash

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


# Keys that do not change what a run learns: its label, where files go, logging, how many
# threads or loader workers, and how missing clips would be collected (the clips themselves
# are fingerprinted separately). Everything else is part of the run's identity.
NEUTRAL_KEYS = ("name", "overwrite", "ckpt_path", "threads", "require_prepared", "paths", "logger", "callbacks",
                "sweep", "trainer.enable_progress_bar", "trainer.log_every_n_steps", "data.num_workers", "data.collect", "data.collect_if_missing")
# Resuming may extend a run (more steps); anything else must match the run it continues.
RESUME_MAY_CHANGE = ("trainer.max_steps",)


# Keys added after runs were recorded, with the value that reproduces what those runs did
# and the sibling that must be there for the key to apply: a record without the key is
# read as if it had that value, so adding a key with a behaviour-preserving default does
# not turn every earlier run into "another config". One line per added key.
ADDED_KEYS: dict[str, tuple[Any, str]] = {
    "world.start": (0.0, "frames"),  # 2026-12-17: target frames started at t + 0 before
    "actions.order": ("near_first", "scheme"),  # 2026-12-17: waypoints were in time order before
    "data.dense_brakes": (False, "stride"),  # 2026-12-17: every stride-th frame only before
    "data.dense_pull_aways": (False, "stride"),  # 2026-12-18: as dense_brakes, for pulling away
    "data.dense_swerves": (False, "stride"),  # 2026-12-18: as dense_brakes, for leaving the lane
    "data.speed_dropout": (0.0, "stride"),  # 2026-12-18: the ego's motion always shown before
    "data.hazard_headway_s": (0.0, "stride"),  # 2026-12-25: the agent-ahead label always within 15 m before
    # 2026-12-18: the model group's schema (ModelConfig) adds the prompt, fixed until then
    "model.prompt": ("Drive: predict the future world, reason if needed, then plan 4 waypoints.", "backbone"),
    "loss.traj_first": (1.0, "traj_sigma"),
    "model.speed_head": (False, "backbone"),  # 2026-12-22: the target-speed head (none before)
    "model.speed_max": (24, "backbone"),
    "loss.speed": (1.0, "traj_sigma"),
    "model.hazard_head": (False, "backbone"),  # 2026-12-22: the hazard head (none before)
    "loss.hazard": (1.0, "traj_sigma"),  # 2026-12-17: every trajectory token weighed alike before
    "loss.hazard_pos_weight": ([1.0, 1.0], "traj_sigma"),  # 2026-12-22: plain BCE before
    "model.scene_head": (False, "backbone"),  # 2026-12-24: the scene head (none before)
    "loss.scene": (1.0, "traj_sigma"),
    "model.heads_read_front": (False, "backbone"),  # 2026-12-24: the heads read the prompt's last state only before
    "model.ego_motion": (True, "backbone"),  # 2026-12-24: the ego's speed and acceleration always shown before
    "model.speed_residual": (False, "backbone"),  # 2026-12-24: the speed head's label always absolute before
    # 2026-12-18: downloaded Bench2Drive sets read in their own format; every clip of the folder, no skipping
    "data.format": ("embedded", "stride"),
    "data.split_file": (None, "stride"),
    "data.skip_missing_clips": (False, "stride"),
    "data.skip_bad_frames": (False, "stride"),
    # 2026-12-19: nuScenes scenes (data.format=nuscenes) and labels of other lengths; 4 waypoints before
    "data.root": (None, "stride"),
    "data.version": ("v1.0-mini", "stride"),
    "data.split": (None, "stride"),
    "data.waypoints": (4, "stride"),
}


# Keys whose type a structured config fixed after runs were recorded: a record's value is
# read as this type (YAML's `timeout_s: 60` composed to 60 before the cot schema, 60.0 since).
RETYPED_KEYS: dict[str, type] = {
    "cot.chat.timeout_s": float,  # 2026-12-18: the cot group's schema (CotConfig)
}


def migrate(config: dict[str, Any]) -> dict[str, Any]:
    """`config` (plain, copied) with every `ADDED_KEYS` key it lacks set to its old value,
    every `RETYPED_KEYS` value in its type, and a disabled `cot` group reduced to
    `enabled: false` (its other keys change nothing then; before the cot schema a
    `cot=off` config held only that key)."""
    d = copy.deepcopy(config)
    if isinstance(d.get("cot"), dict) and d["cot"].get("enabled") is False:
        d["cot"] = {"enabled": False}
    for dotted, kind in RETYPED_KEYS.items():
        node, leaf = _parent(d, dotted)
        if isinstance(node, dict) and isinstance(node.get(leaf), (int, float)) and not isinstance(node[leaf], bool):
            node[leaf] = kind(node[leaf])
    for dotted, (value, sibling) in ADDED_KEYS.items():
        node, leaf = _parent(d, dotted)
        if isinstance(node, dict) and sibling in node and leaf not in node:
            node[leaf] = copy.deepcopy(value)
    return d


def _parent(d: dict[str, Any], dotted: str) -> tuple[Any, str]:
    """The node holding `dotted`'s last key (None where a parent is missing), and that key."""
    *parents, leaf = dotted.split(".")
    node: Any = d
    for k in parents:
        node = node.get(k) if isinstance(node, dict) else None
    return node, leaf


class RunConfigError(ValueError):
    """A run folder holds a run of another config; the message names the keys that differ."""


def _plain(config: DictConfig | Mapping[str, Any]) -> dict[str, Any]:
    if isinstance(config, DictConfig):
        return OmegaConf.to_container(config, resolve=True)  # type: ignore[return-value]
    return copy.deepcopy(dict(config))


def _drop(d: dict[str, Any], dotted: str) -> None:
    *parents, leaf = dotted.split(".")
    for k in parents:
        d = d.get(k) if isinstance(d.get(k), dict) else {}
    d.pop(leaf, None)


def run_config(config: DictConfig | Mapping[str, Any], ignore: tuple[str, ...] = ()) -> dict[str, Any]:
    """The resolved config without `NEUTRAL_KEYS` (and `ignore`), path values written
    relative to the `paths` group (`${paths.cache}/targets`), so moving the data or the runs
    elsewhere does not change what the run is; keys added since (`ADDED_KEYS`) filled in."""
    d = migrate(_plain(config))
    paths = {k: str(v) for k, v in (d.get("paths") or {}).items() if isinstance(v, str) and v}
    for key in (*NEUTRAL_KEYS, *ignore):
        _drop(d, key)

    def rel(x: Any) -> Any:
        if isinstance(x, dict):
            return {k: rel(v) for k, v in x.items()}
        if isinstance(x, list):
            return [rel(v) for v in x]
        if isinstance(x, str):
            for k, root in sorted(paths.items(), key=lambda kv: -len(kv[1])):  # the longest root first
                if x == root or x.startswith(root.rstrip("/") + "/"):
                    return "${paths." + k + "}" + x[len(root.rstrip("/")):]
        return x

    return rel(d)


def config_hash(config: DictConfig | Mapping[str, Any], data: str | None = None) -> str:
    """12 hex digits naming what the run is: `run_config` and the clips' fingerprint."""
    return stable_hash({"config": run_config(config), "data": data}, 12)


def config_diff(old: DictConfig | Mapping[str, Any], new: DictConfig | Mapping[str, Any],
                ignore: tuple[str, ...] = ()) -> list[str]:
    """`key: old -> new` for every leaf where the two `run_config`s differ (sorted)."""
    def flat(x: Any, prefix: str = "") -> dict[str, Any]:
        if isinstance(x, dict) and x:
            out: dict[str, Any] = {}
            for k, v in x.items():
                out.update(flat(v, f"{prefix}{k}."))
            return out
        return {prefix[:-1]: x}

    a, b = flat(run_config(old, ignore)), flat(run_config(new, ignore))
    missing = "(absent)"
    return [f"{k}: {a.get(k, missing)!r} -> {b.get(k, missing)!r}" for k in sorted(set(a) | set(b))
            if a.get(k, missing) != b.get(k, missing)]


def check_same_run(recorded: Mapping[str, Any], cfg: DictConfig, data: str | None, where: Path,
                   resume: bool = False) -> None:
    """Raise `RunConfigError` unless `recorded` (a results.json or run.json body: `config`,
    `data_fingerprint`) is the run `cfg` and the clips fingerprinted `data` would make.
    `resume`: the keys of `RESUME_MAY_CHANGE` may differ. A record from before data
    fingerprints is compared on its config alone."""
    ignore = RESUME_MAY_CHANGE if resume else ()
    diff = config_diff(recorded.get("config") or {}, cfg, ignore)
    old_data = recorded.get("data_fingerprint")
    if old_data is not None and data is not None and old_data != data:
        diff.append(f"clips: fingerprint {old_data} -> {data} (clips were added, removed or changed)")
    if diff:
        shown = "; ".join(diff[:8]) + (f"; and {len(diff) - 8} more" if len(diff) > 8 else "")
        what = "resume" if resume else "reuse"
        raise RunConfigError(f"{where} holds a run of another config, so it cannot {what} it: {shown}. "
                             "Train it as a new run with another name=..., or overwrite=true to replace this one.")


def run_record(cfg: DictConfig, metrics: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    """The results.json body every run writes."""
    return {
        "name": cfg.get("name"),
        "seed": cfg.get("seed"),
        "metrics": metrics,
        "git": git_state(),
        "hydra": hydra_facts(),
        "config": OmegaConf.to_container(cfg, resolve=True),
        "config_hash": config_hash(cfg, extra.get("data_fingerprint")),
        "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        **extra,
    }
