"""python -m deepsight.train [+ablation=NAME] [trainer=cpu|gpu|ddp|fsdp] [key=value ...]

Reads the order of the paper top to bottom: clips -> CoT annotations -> world targets ->
model -> cached vision features (all `deepsight.prepare`) -> data module -> Lightning
trainer -> results.json. Everything frozen (target encoder, vision tower, annotator) runs
once and is cached, so an epoch only trains the LLM, the world queries and the heads;
`require_prepared=true` refuses to make any of it (`python -m deepsight.prepare` does).
"""

from __future__ import annotations

import json
import logging
import time
import warnings
from pathlib import Path
from typing import Any

import hydra
import lightning as L
import numpy as np
import torch
from hydra.utils import instantiate
from lightning.pytorch.callbacks import Callback, ModelCheckpoint, ProgressBar
from lightning.pytorch.loggers import CSVLogger, Logger, WandbLogger
from lightning.pytorch.utilities import rank_zero_only
from omegaconf import DictConfig, OmegaConf

from deepsight.atomic import write_json_atomic
from deepsight.data.clips import Clip, clip_source, folder_fingerprint
from deepsight.data.config import DataConfig
from deepsight.data.datamodule import DeepSightDataModule
from deepsight.data.samples import SampleBuilder
from deepsight.lit_module import DeepSightLitModule, OptimConfig
from deepsight.model.deepsight import DeepSightModel
from deepsight.model.run import config_record, tokenizer_record
from deepsight.prepare import prepare
from deepsight.runinfo import check_same_run, config_hash, run_record
from deepsight.schemas import TrainConfig  # noqa: F401  (registers the structured config the CLI composes)

log = logging.getLogger("deepsight.train")
CONF = str(Path(__file__).resolve().parents[2] / "conf")


def existing_clips_fingerprint(cfg: DictConfig) -> str | None:
    """The fingerprint of the clips `cfg.data.clips` holds now (None: no clips yet), read
    as `data.format` and chosen by `data.split_file`, as `prepare` reads them."""
    return folder_fingerprint(*clip_source(cfg.data))


def sample_inputs(data: DataConfig, clips: list[Clip], model: DeepSightModel, targets: Any) -> dict[str, Any]:
    """How this run's samples are built, for the closed-loop agent to build the same ones
    (`deepsight.model.load_run`): cameras, history, yaw offset, the clips' JPEG quality
    (live frames take the same round trip), and the frozen encoders' fingerprints."""
    from deepsight.cache import hash_weights

    quality = sorted({c.meta.get("jpeg_quality") for c in clips}, key=str)
    return {
        "cameras": list(data.cameras), "history_camera": data.history_camera,
        "pad_history": data.pad_history, "theta_offset": float(data.theta_offset),
        "labels": data.labels, "stride": data.stride,
        "jpeg_quality": quality[0] if len(quality) == 1 else None,
        # a frozen tower's fingerprint; a trained one is part of the checkpoint's weights
        "vision_tower": hash_weights(model.vision_tower) if model.cfg.model.freeze_vision else None,
        "world_target_encoder": str(getattr(targets.encoder, "source", "")) if targets is not None else None,
        "world_target_fingerprint": targets.encoder.fingerprint() if targets is not None else None,
    }


def build_strategy(trainer_cfg: dict[str, Any]) -> dict[str, Any]:
    """FSDP's wrap policy must be a set of classes: resolve the names YAML gives."""
    wrap = trainer_cfg.pop("fsdp_wrap", None)
    if trainer_cfg.get("strategy") == "fsdp":
        import transformers.models.qwen2_5_vl.modeling_qwen2_5_vl as qwen
        from lightning.pytorch.strategies import FSDPStrategy

        classes = {getattr(qwen, n) for n in wrap or []}
        trainer_cfg["strategy"] = FSDPStrategy(auto_wrap_policy=classes, activation_checkpointing_policy=classes)
    return trainer_cfg



def keep_earlier_csv(csv_dir: Path) -> Path | None:
    """Move an earlier attempt's metrics.csv aside (metrics.1.csv, ...): Lightning's CSVLogger
    deletes it when a resumed run starts logging into the same folder."""
    current = csv_dir / "metrics.csv"
    if not current.is_file():
        return None
    n = 1
    while (csv_dir / f"metrics.{n}.csv").exists():
        n += 1
    kept = current.rename(csv_dir / f"metrics.{n}.csv")
    log.info("kept the earlier attempt's metrics as %s", kept)
    return kept

CURVE_KEYS = ("train/loss", "val/loss", "val/l2_avg", "val/l2_ratio_to_cv")
CURVE_POINTS = 100  # per key: enough to draw, small enough to keep in results.json


def training_curves(metrics_csv: Path) -> dict[str, list[list[float]]]:
    """{key: [[step, value], ...]} of CURVE_KEYS from a CSV logger's metrics.csv, thinned to
    at most CURVE_POINTS (the last kept), so the kept run record can draw its curves."""
    import pandas as pd

    if not metrics_csv.is_file():
        return {}
    try:
        frame = pd.read_csv(metrics_csv)
    except (OSError, ValueError) as e:  # a broken log must not cost the finished run its record
        log.warning("%s: unreadable (%s): the run's record keeps no training curves", metrics_csv, e)
        return {"error": f"{metrics_csv}: {type(e).__name__}: {e}"}
    out: dict[str, list[list[float]]] = {}
    for key in CURVE_KEYS:
        if key not in frame or "step" not in frame:
            continue
        pts = frame[["step", key]].dropna().to_numpy(dtype=float)
        if len(pts) > CURVE_POINTS:
            idx = np.unique(np.r_[np.linspace(0, len(pts) - 1, CURVE_POINTS).round().astype(int), len(pts) - 1])
            pts = pts[idx]
        out[key] = [[int(st), float(v)] for st, v in pts]
    return out


def _makes(make: Any, cls: type) -> bool:
    """Whether an instantiated partial builds a `cls` (a target may also be a function)."""
    return isinstance(make.func, type) and issubclass(make.func, cls)


def build_loggers(nodes: DictConfig | None, run_dir: Path, run_name: str, config: dict[str, Any]) -> list[Logger]:
    """The `logger` group's loggers (null entries skipped), all saving into `run_dir`; a W&B
    logger also gets the run's name and resolved config (whatever its YAML key)."""
    loggers: list[Logger] = []
    for node in (nodes or {}).values():
        if node is None:
            continue
        # partial, then called: `config` is also instantiate's own first parameter
        make = instantiate(node, _convert_="all", _partial_=True)
        extra: dict[str, Any] = {}
        if _makes(make, WandbLogger):
            # offline also keeps Lightning from trying to upload checkpoints
            extra = {"name": run_name, "config": config, "offline": node.get("mode") == "offline"}
        logger = make(save_dir=str(run_dir), **extra)
        if isinstance(logger, CSVLogger):
            keep_earlier_csv(Path(logger.log_dir))
        loggers.append(logger)
    return loggers


def build_callbacks(nodes: DictConfig | None, run_dir: Path, progress_bar: bool) -> list[Callback]:
    """The `callbacks` group's callbacks (null entries skipped); a ModelCheckpoint without a
    dirpath writes into <run>/checkpoints; progress bars only when `progress_bar`."""
    callbacks: list[Callback] = []
    for node in (nodes or {}).values():
        if node is None:
            continue
        make = instantiate(node, _convert_="all", _partial_=True)
        if _makes(make, ProgressBar) and not progress_bar:
            continue
        extra = {}
        if _makes(make, ModelCheckpoint) and node.get("dirpath") is None:
            extra = {"dirpath": run_dir / "checkpoints"}
        callbacks.append(make(**extra))
    return callbacks


def train(cfg: DictConfig, run_dir: Path | None = None) -> dict[str, Any]:
    """Train one configuration into `run_dir` (default: the Hydra job's output dir)."""
    if run_dir is None:
        from hydra.core.hydra_config import HydraConfig

        run_dir = Path(HydraConfig.get().runtime.output_dir)
    run_dir = Path(run_dir)
    results_path, started_path = run_dir / "results.json", run_dir / "run.json"
    if not cfg.overwrite:  # reuse or resume only the run this config makes (runinfo.check_same_run)
        if results_path.is_file() and cfg.ckpt_path is None:
            record = json.loads(results_path.read_text())
            check_same_run(record, cfg, existing_clips_fingerprint(cfg), run_dir)
            log.info("%s exists: this run finished before (overwrite=true trains again)", results_path)
            print(summary(record, results_path))
            return record
        if cfg.ckpt_path == "last" and (run_dir / "checkpoints" / "last.ckpt").is_file():
            started = started_path if started_path.is_file() else results_path
            if started.is_file():
                check_same_run(json.loads(started.read_text()), cfg, existing_clips_fingerprint(cfg), run_dir,
                               resume=True)
            else:
                log.warning("%s: no run.json to check the resumed config against (a run from before run records)",
                            run_dir)
    if cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    t0 = time.perf_counter()
    p = prepare(cfg)  # seeds, then clips, CoT, world targets, model, vision features
    data, clips, rejected, data_fp, keys = p.data, p.clips, p.rejected, p.data_fingerprint, p.keys
    model, targets, vision, cot_index, timing = p.model, p.targets, p.vision, p.cot_index, dict(p.timing)
    if rank_zero_only.rank == 0:  # under DDP every rank runs this script; the records are rank 0's
        write_json_atomic(started_path, {"config": OmegaConf.to_container(cfg, resolve=True),
                                         "data_fingerprint": data_fp, "config_hash": config_hash(cfg, data_fp),
                                         "started_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
    processor = model.make_processor()
    pad = data.pad_history

    sample_args = dict(world_targets=targets, cot=cot_index.as_source() if cot_index else None,
                       cot_enabled=bool(cfg.cot.enabled), theta_offset=float(data.theta_offset), vision=vision,
                       labels=data.labels, pad_history=pad, waypoints=data.waypoints,
                       hazards=bool(model.cfg.model.hazard_head), scene=bool(model.cfg.model.scene_head),
                       hazard_headway_s=float(data.hazard_headway_s))
    builder = SampleBuilder(clips, data.cameras, data.history_camera, speed_dropout=data.speed_dropout, **sample_args)
    # validation samples also carry the agents' future boxes (the open-loop collision rate)
    val_builder = SampleBuilder(clips, data.cameras, data.history_camera, future_boxes=True, **sample_args)
    balance: dict[str, Any] = {}
    keyframe_gain = float(data.keyframe_gain)
    weighted = data.balance_standstill or keyframe_gain > 0

    def train_weights(train_keys: list) -> Any:  # computed on the training split only
        from deepsight.data.balance import keyframe_weights, motions, standstill_weights

        speed, wp = motions(builder, train_keys)
        w = np.ones(len(train_keys))
        if data.balance_standstill:
            ws, stats = standstill_weights(speed, wp)
            log.info("%s", stats.format())
            balance["standstill"], w = stats.to_dict(), w * ws
        if keyframe_gain > 0:
            wk, kstats = keyframe_weights(speed, wp, keyframe_gain)
            log.info("%s", kstats.format())
            balance["keyframes"], w = kstats.to_dict(), w * wk
        return w

    dm = DeepSightDataModule(clips, keys, builder, processor, batch_size=data.batch_size,
                             val_fraction=data.val_fraction, num_workers=data.num_workers,
                             max_val_samples=data.max_val_samples,
                             train_weights=train_weights if weighted else None, val_builder=val_builder)
    log.info("data: %d clips (%d rejected), %d train / %d val samples, %d dropped by CoT filtering",
             len(clips), len(rejected), len(dm.train_keys), len(dm.val_keys), p.dropped)

    trainer_cfg = build_strategy(OmegaConf.to_container(cfg.trainer, resolve=True))
    inputs = sample_inputs(data, clips, model, targets)
    lit = DeepSightLitModule(config_record(model.cfg), tokenizer_record(model.tokenizer, model.cfg),
                             OptimConfig(**cfg.optim), total_steps=int(trainer_cfg.get("max_steps", -1)),
                             inputs=inputs, model=model)
    loggers = build_loggers(cfg.logger, run_dir, f"{cfg.name}-seed{cfg.seed}",
                            OmegaConf.to_container(cfg, resolve=True))
    wandb_logger = next((lg for lg in loggers if isinstance(lg, WandbLogger)), None)
    callbacks = build_callbacks(cfg.callbacks, run_dir, bool(trainer_cfg.get("enable_progress_bar", True)))
    ckpt = next((cb for cb in callbacks if isinstance(cb, ModelCheckpoint)), None)
    trainer = L.Trainer(**trainer_cfg, default_root_dir=str(run_dir), logger=loggers or False, callbacks=callbacks)

    resume = None
    if cfg.ckpt_path == "last":
        previous = run_dir / "checkpoints" / "last.ckpt"
        resume = str(previous) if previous.is_file() else None
        log.info("resuming from %s" if resume else "no %s yet: starting fresh", resume or previous)
    elif cfg.ckpt_path:
        resume = str(cfg.ckpt_path)
    t = time.perf_counter()
    with warnings.catch_warnings():  # the frozen vision tower is in eval mode by design
        warnings.filterwarnings("ignore", message=r"Found \d+ module\(s\) in eval mode")
        trainer.fit(lit, datamodule=dm, ckpt_path=resume)
    timing["fit_s"] = time.perf_counter() - t
    last = run_dir / "checkpoints" / "last.ckpt"
    trainer.save_checkpoint(last)  # the final state (save_last only runs after a validation)
    final = trainer.validate(lit, datamodule=dm, verbose=False)[0] if dm.val_keys else {}
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
    metrics.update({k: float(v) for k, v in final.items()})
    timing["total_s"] = time.perf_counter() - t0

    record = run_record(cfg, metrics, {
        "status": "finished",
        "data_fingerprint": data_fp,
        "global_step": trainer.global_step,
        "resumed_from": resume,
        "start_step": lit.start_step,
        "checkpoint": str(last),
        "best_checkpoint": str(ckpt.best_model_path or "") if ckpt else "",
        "decode_failures": lit.decode_failures,  # why generations were malformed, on the last validation
        "parameters": model.count_parameters(),
        "tokens_per_sample": processor.token_budget(builder(dm.train_keys[0])),
        "data": {"clips": len(clips), "rejected_clips": rejected, "train_samples": len(dm.train_keys),
                 "val_samples": len(dm.val_keys), "dropped_by_cot": p.dropped, "cot": p.stats.get("cot"),
                 # a downloaded Bench2Drive set: the audit's counts (NaN compasses filled, parked
                 # cars held, bad frames and the samples skipped for them) and the split file's
                 **{k: p.stats[k] for k in ("bench2drive", "split") if k in p.stats},
                 "sample_weights": balance or None,
                 "world_targets": p.stats.get("world_targets"),
                 "vision_cache": p.stats.get("vision_cache")},
        "timing": timing,
        "wandb_dir": str(Path(wandb_logger.experiment.dir).parent) if wandb_logger else None,
        # loss and validation curves from the CSV log, for the reports' training-curve figures
        "curves": next((training_curves(Path(lg.log_dir) / "metrics.csv") for lg in loggers
                        if isinstance(lg, CSVLogger)), {}),
    })
    if trainer.is_global_zero:
        write_json_atomic(results_path, record)
        print(summary(record, results_path))
    if wandb_logger is not None:
        import wandb

        wandb.finish()  # or the next job of a multirun reuses this run
    return record


def summary(record: dict[str, Any], path: Path) -> str:
    """The few lines a researcher looks at first: validation errors against the
    constant-velocity baseline, the loss terms, where everything went."""
    m, d = record["metrics"], record["data"]
    lines = [f"{record['name']} (seed {record['seed']}): {record['global_step']} steps, "
             f"{d['train_samples']} train / {d['val_samples']} val samples from {d['clips']} clips"]
    if d.get("bench2drive"):
        b = d["bench2drive"]
        lines.append(f"  bench2drive: compass NaN on {b['nan_compass']} of {b['frames']} frames (previous heading "
                     f"used), {len(b['bad_frames'])} bad frames, {b['samples_skipped']} samples skipped")
    if d.get("split") and d["split"]["missing"]:
        lines.append(f"  split file: {len(d['split']['missing'])} listed clips missing: "
                     f"{', '.join(d['split']['missing'])}")
    if "val/l2_avg" in m:
        horizons = "  ".join(f"{t} {m[f'val/l2_{t}']:.2f}" for t in ("0.5s", "1s", "1.5s", "2s"))
        lines.append(f"  val L2 (m): {horizons}  avg {m['val/l2_avg']:.3f} vs constant velocity "
                     f"{m['val/l2_cv_avg']:.3f} (ratio {m['val/l2_ratio_to_cv']:.2f}); "
                     f"decode failures {int(m['val/decode_failures'])} of {int(m['val/samples'])}")
    for name in ("turn", "brake"):  # the subsets constant velocity gets wrong
        if f"val/l2_{name}" in m:
            lines.append(f"  val L2 on {name} samples ({int(m[f'val/{name}_samples'])}): "
                         f"{m[f'val/l2_{name}']:.3f} (ratio to constant velocity "
                         f"{m[f'val/l2_{name}_ratio_to_cv']:.2f})")
    for reason, n in sorted(record.get("decode_failures", {}).items(), key=lambda kv: -kv[1]):
        lines.append(f"    decode failure x{n}: {reason}")
    losses = "  ".join(f"{k.removeprefix('val/loss_')} {v:.3f}" for k, v in m.items() if k.startswith("val/loss_"))
    lines.append(f"  val losses: {losses}")
    lines.append(f"  results: {path}\n  checkpoint: {record['checkpoint']}")
    return "\n".join(lines)


@hydra.main(config_path=CONF, config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> float | None:
    record = train(cfg)
    return record.get("metrics", {}).get("val/l2_avg")


if __name__ == "__main__":
    main()
