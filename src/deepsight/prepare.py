"""python -m deepsight.prepare [+ablation=NAME] [key=value ...]

Everything a training run needs before its first step, made once and cached, with the
same overrides as `python -m deepsight.train`: the clips (collected by the expert when
the folder is empty and `data.collect_if_missing`), the adaptive-CoT annotations, the
world-target encoder (pretrained on the clips when not cached) and its target features,
and the frozen vision tower's features. Training calls `prepare` itself, so running this
first is optional on one machine; it is what a cluster runs once before many jobs.

`require_prepared=true` makes a missing artifact an error that names it and this command
instead of making it (a job must not pretrain on a GPU node, or eight DDP ranks race on one
cache). Under Lightning's DDP the extra ranks start inside `trainer.fit`, after rank 0 has
prepared everything, so they always run with require on and only read the caches.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import hydra
import lightning as L
from omegaconf import DictConfig, OmegaConf

from deepsight.cache import NotPreparedError
from deepsight.config import ConfigError
from deepsight.data.clips import Clip, ClipError, clips_fingerprint, find_clips, select_listed
from deepsight.data.config import DataConfig
from deepsight.data.datamodule import select_keys
from deepsight.model.config import DeepSightConfig, WorldSpec
from deepsight.model.deepsight import DeepSightModel
from deepsight.schemas import TrainConfig  # noqa: F401  (registers the structured config the CLI composes)

log = logging.getLogger("deepsight.prepare")
CONF = str(Path(__file__).resolve().parents[2] / "conf")


@dataclass
class Prepared:
    """What `prepare` made or found: the inputs of the data module and the model."""

    data: DataConfig
    clips: list[Clip]
    rejected: list[tuple[str, str]]  # (clip folder, reason) of every clip not used
    data_fingerprint: str
    keys: list  # SampleKey of every sample CoT filtering kept
    dropped: int  # samples CoT filtering dropped
    model: DeepSightModel
    cot_index: Any = None  # deepsight.cot.CotIndex, or None with CoT off
    targets: Any = None  # deepsight.targets.WorldTargets, or None with world=none
    vision: Any = None  # deepsight.data.vision_cache.VisionFeatureCache, or None
    stats: dict[str, Any] = field(default_factory=dict)  # cot / world_targets / vision_cache reports
    timing: dict[str, float] = field(default_factory=dict)


def load_clips(data: DataConfig, require: bool = False, cache: Path | None = None,
               stats: dict[str, Any] | None = None) -> tuple[list[Clip], list[tuple[str, str]]]:
    """The clips of `data.clips` (those `data.split_file` lists), read as `data.format`;
    when the folder holds none and `data.collect_if_missing` (and not `require`), each
    collection of `data.collect` is run first (a folder someone filled is used as it is).
    Broken clips are returned with their reasons. Bench2Drive clips are audited (every
    frame read once, cached under `cache`); what the audit and the split file found goes
    into `stats` (`bench2drive`, `split`), and bad frames are an error unless
    `data.skip_bad_frames`."""
    root = Path(data.clips)
    cams = tuple(data.cameras)
    if data.format in ("bench2drive", "nuscenes"):  # the JPEGs of every camera a sample reads are checked
        cams = tuple(dict.fromkeys([*cams, data.history_camera]))
    stats = {} if stats is None else stats
    empty = not root.is_dir() or not find_clips(root, fmt=data.format).clips
    if empty and require:
        raise NotPreparedError(f"clips: {root} holds none")
    if empty and data.collect_if_missing:
        from deepsight.sim.collect import collect  # the embedded world, only when needed

        for entry in data.collect:
            overrides = [*entry, f"out={root}"]
            log.info("no clips in %s: collecting them with the expert (%s)", root, " ".join(overrides))
            log.info("collected: %s", collect(overrides))
    scan = find_clips(root, cams, data.format)
    if data.split_file:
        scan, split = select_listed(scan, data.split_file)
        if split.missing and not data.skip_missing_clips:
            raise ClipError(f"data.split_file={data.split_file}: {len(split.missing)} of its {split.listed} clips are "
                            f"not in {root}: {', '.join(split.missing)} (set data.skip_missing_clips=true to use "
                            "the others)")
        if split.missing:
            log.warning("data.split_file=%s: %d listed clips are not in %s, skipped: %s", data.split_file,
                        len(split.missing), root, ", ".join(split.missing))
        log.info("data.split_file=%s: %d of %d listed clips found (%d folders not listed)", data.split_file,
                 split.listed - len(split.missing), split.listed, split.unlisted)
        stats["split"] = {"split_file": split.split_file, "listed": split.listed, "missing": split.missing,
                          "unlisted": split.unlisted}
    if data.format == "nuscenes" and data.split:  # the devkit's named scene lists (data.split)
        from deepsight.data.nuscenes import select_split

        scan = select_split(scan, data.split)
    clips, broken = scan.clips, list(scan.rejected)
    if data.format == "bench2drive":
        from deepsight.data.bench2drive import audit_clips, bad_frames_error

        clips, failed, report = audit_clips(clips, cache)
        broken += failed
        if report.bad_frames and not data.skip_bad_frames:
            raise bad_frames_error(report.bad_frames, root)
        log.info("%s", report.format())
        stats["bench2drive"] = report
    rejected = [(str(p), r) for p, r in broken]
    for p, r in rejected:
        log.warning("clip not used: %s (%s)", p, r)
    if not clips:
        raise FileNotFoundError(f"{root}: no usable clips ({len(rejected)} rejected)")
    return clips, rejected


def model_config(cfg: DictConfig, world: WorldSpec) -> DeepSightConfig:
    m = OmegaConf.to_container(cfg.model, resolve=True)
    m["cot"] = bool(cfg.cot.enabled)  # the cot group's switch, not a model-group key
    return DeepSightConfig.from_dict({
        "model": m, "world": world, "actions": OmegaConf.to_container(cfg.actions, resolve=True),
        "loss": OmegaConf.to_container(cfg.loss, resolve=True)})


def must_exist(cfg: DictConfig) -> bool:
    """Whether a missing artifact is an error: require_prepared, or a DDP rank other than
    a node's first (Lightning sets LOCAL_RANK in the ranks it launches)."""
    return bool(cfg.get("require_prepared", False)) or int(os.environ.get("LOCAL_RANK", "0")) > 0


def prepare_command() -> str:
    """This command with the running job's overrides (those of the training it serves)."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return "python -m deepsight.prepare <the same overrides>"
    task = [o for o in HydraConfig.get().overrides.task if not o.startswith("require_prepared")]
    return " ".join(["python -m deepsight.prepare", *task])


def prepare(cfg: DictConfig, progress: bool = True) -> Prepared:
    """Clips -> CoT annotations -> world targets -> model -> vision features, each cached;
    with `must_exist(cfg)` nothing is made, and a missing artifact is a NotPreparedError
    naming it and `python -m deepsight.prepare`."""
    try:
        return _prepare(cfg, must_exist(cfg), progress)
    except NotPreparedError as e:
        raise NotPreparedError(f"{e}; run `{prepare_command()}` first (or leave require_prepared=false to make "
                               "it now)") from e


def _prepare(cfg: DictConfig, require: bool, progress: bool) -> Prepared:
    # seeded here, so the frozen vision tower (and the cache keyed by its weights) is the
    # one `train` makes
    L.seed_everything(cfg.seed, workers=True)
    timing: dict[str, float] = {}
    stats: dict[str, Any] = {}
    t = t0 = time.perf_counter()
    data = DataConfig.from_cfg(cfg.data)
    if data.waypoints != int(cfg.actions.waypoints):  # labels and action tokens must hold as many
        raise ConfigError(f"data.waypoints={data.waypoints} but actions.waypoints={cfg.actions.waypoints}: the "
                          "labels and the model's plan must have as many waypoints (set both, e.g. "
                          "data=nuscenes actions.waypoints=6)")
    if data.format == "nuscenes" and cfg.world.mode != "none" and cfg.world.view == "bev" \
            and cfg.world.source != "annotations":
        raise ConfigError(f"world.source={cfg.world.source} with data.format=nuscenes: nuScenes has no top-down "
                          "camera; its BEV targets are drawn from the keyframes' boxes (world.source=annotations), "
                          "or use world.view=front (CAM_FRONT)")
    if cfg.model.get("heads_read_front") and data.cameras[:1] != ["rgb_front"]:
        raise ConfigError(f"model.heads_read_front=true reads the first camera as the front one, and "
                          f"data.cameras starts with {data.cameras[:1]}: put rgb_front first")
    clips, rejected = load_clips(data, require, Path(cfg.paths.cache) / "bench2drive", stats)
    pad = data.pad_history
    # Bench2Drive clips: samples that need a bad frame are left out before anything reads
    # them (load_clips has already refused bad frames unless data.skip_bad_frames)
    usable = None
    if data.format == "bench2drive":
        from deepsight.data.bench2drive import usable_frames

        usable = usable_frames(pad)
    extra: list = []
    for category, on in (("brake", data.dense_brakes), ("pull_away", data.dense_pull_aways),
                         ("swerve", data.dense_swerves)):
        if on:
            from deepsight.data.label_stats import dense_keys

            found = dense_keys(clips, data.stride, category, data.labels, pad, cache=Path(cfg.paths.cache) / "dense_keys",
                               keep=usable)
            log.info("data.dense_%ss: %d %s frames between the every-%d samples added", category, len(found),
                     category, data.stride)
            extra += found
    usable_keys, skipped = select_keys(clips, data.stride, usable, pad, extra, data.waypoints)
    frames = [(clips[k.clip], k.frame) for k in usable_keys]
    if "bench2drive" in stats:
        stats["bench2drive"].samples_skipped = skipped
        if skipped:
            log.warning("data.skip_bad_frames: %d samples skipped, they need one of the %d bad frames", skipped,
                        len(stats["bench2drive"].bad_frames))
        stats["bench2drive"] = stats["bench2drive"].to_dict()
    timing["clips_s"] = time.perf_counter() - t0

    # adaptive CoT targets (annotated once, cached); rejected frames are dropped and counted
    t = time.perf_counter()
    cot_index = None
    if cfg.cot.enabled:
        from deepsight.cot import build_cot_index

        cot_index = build_cot_index(cfg.cot, clips, frames, progress=progress, require=require)
        stats["cot"] = cot_index.report.to_dict()
        log.info("%s", cot_index.report.format())
    keep = usable
    if cot_index is not None:
        keep = cot_index.usable if usable is None else (lambda c, f: usable(c, f) and cot_index.usable(c, f))
    keys, dropped = select_keys(clips, data.stride, keep, pad, extra, data.waypoints)
    dropped -= skipped  # those are counted as skipped, not as dropped by CoT filtering
    timing["cot_s"] = time.perf_counter() - t

    # world targets: a frozen encoder's features (or codes) of the future frames, cached
    t = time.perf_counter()
    targets = None
    if cfg.world.mode != "none":
        from deepsight.targets import build_world_targets

        targets = build_world_targets(cfg.world, theta_offset=data.theta_offset, progress=progress, require=require,
                                      clip_format=data.format)
        stats["world_targets"] = str(targets.prepare([(clips[k.clip], k.frame) for k in keys], progress, require))
    world = WorldSpec.from_encoder(targets.encoder if targets else None, int(cfg.world.get("frames", 1)))
    timing["targets_s"] = time.perf_counter() - t

    # the model; the tiny tokenizer also learns the CoT vocabulary
    summaries = sorted({r.summary for r in cot_index.records.values() if r.summary}) if cot_index else []
    model = DeepSightModel.from_config(model_config(cfg, world), extra_texts=summaries)

    t = time.perf_counter()
    vision = None
    if cfg.model.cache_vision:
        from deepsight.data.vision_cache import VisionFeatureCache

        vision = VisionFeatureCache(model, data.cameras, data.history_camera,
                                    Path(cfg.paths.cache) / "vision", pad_history=pad)
        stats["vision_cache"] = str(vision.prepare(clips, keys, progress, require))
    timing["vision_s"] = time.perf_counter() - t
    return Prepared(data, clips, rejected, clips_fingerprint(clips), keys, dropped, model, cot_index, targets,
                    vision, stats, timing)


@hydra.main(config_path=CONF, config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    if cfg.threads:
        import torch

        torch.set_num_threads(int(cfg.threads))
    p = prepare(cfg)
    print(f"prepared for {cfg.name} (seed {cfg.seed}): {len(p.clips)} clips ({len(p.rejected)} rejected), "
          f"{len(p.keys)} samples ({p.dropped} dropped by CoT filtering)")
    for what, report in p.stats.items():
        print(f"  {what}: {report}")
    print(f"  seconds: {', '.join(f'{k} {v:.1f}' for k, v in p.timing.items())}")


if __name__ == "__main__":
    main()
