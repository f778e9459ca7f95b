"""The thin LightningModule: losses in, logs and optimizer out. The model is plain nn.Module
code in deepsight.model; this file only wires it to Lightning."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import lightning as L
import numpy as np
import torch

from deepsight.conventions import constant_velocity
from deepsight.metrics.open_loop import collision_rates, l2_at, l2_errors, manoeuvre_masks


@dataclass
class OptimConfig:
    lr: float = 3e-4
    weight_decay: float = 0.01
    betas: tuple[float, float] = (0.9, 0.95)
    warmup_steps: int = 50
    min_lr_ratio: float = 0.1


class DeepSightLitModule(L.LightningModule):
    """`model_config` (DeepSightConfig as a dict), `tokenizer` (`deepsight.model.run.
    tokenizer_record`) and `inputs` (how samples were built: cameras, history, JPEG quality,
    the frozen encoders' fingerprints) are saved as hyperparameters, so a checkpoint alone
    rebuilds the model: `DeepSightLitModule.load_from_checkpoint(path)` or
    `deepsight.model.load_run(path)`. `model` (already built from those) skips the rebuild."""

    def __init__(self, model_config: dict[str, Any], tokenizer: dict[str, Any], optim: dict[str, Any] | OptimConfig,
                 total_steps: int, inputs: dict[str, Any] | None = None, decode_val: bool = True,
                 model: torch.nn.Module | None = None):
        super().__init__()
        optim = optim if isinstance(optim, OptimConfig) else OptimConfig(**optim)
        self.save_hyperparameters({"model_config": model_config, "tokenizer": tokenizer,
                                   "optim": {**asdict(optim), "betas": list(optim.betas)},
                                   "total_steps": int(total_steps), "inputs": inputs or {}, "decode_val": decode_val})
        if model is None:
            from deepsight.model.run import build_model

            model = build_model(model_config, tokenizer)
        self.model = model
        self.optim = optim
        self.total_steps = max(1, total_steps)
        self.decode_val = decode_val
        self._val: dict[str, list] = {}
        self.decode_failures: dict[str, int] = {}  # reason -> count, of the last validation
        self.start_step = 0  # > 0 when the run resumed from a checkpoint

    def on_train_start(self) -> None:
        self.start_step = self.trainer.global_step

    def training_step(self, batch: Any, batch_idx: int) -> torch.Tensor:
        out = self.model(batch)
        bs = batch.batch_size
        self.log("train/loss", out.loss, prog_bar=True, batch_size=bs)
        for name, value in out.losses.items():
            self.log(f"train/loss_{name}", value, batch_size=bs)
        return out.loss

    def on_validation_epoch_start(self) -> None:
        self._val = {"l2": [], "l2_cv": [], "fail": [], "gt": [], "speed": [], "pred": [], "boxes": []}
        self.decode_failures = {}

    def validation_step(self, batch: Any, batch_idx: int) -> None:
        out = self.model(batch)
        bs = batch.batch_size
        self.log("val/loss", out.loss, batch_size=bs, sync_dist=True)
        for name, value in out.losses.items():
            self.log(f"val/loss_{name}", value, batch_size=bs, sync_dist=True)
        if not self.decode_val:
            return
        preds = self.model.predict(batch)
        gt = batch.waypoints.detach().cpu().numpy()  # [B, 4, 2]
        pred = np.stack([p.waypoints for p in preds])
        self._val["l2"].append(l2_errors(pred, gt))
        self._val["l2_cv"].append(l2_errors(constant_velocity(batch.speed.cpu().numpy()), gt))
        self._val["gt"].append(gt)
        self._val["speed"].append(batch.speed.cpu().numpy())
        if batch.meta and all("future_boxes" in m for m in batch.meta):
            self._val["pred"].append(pred)
            self._val["boxes"] += [m["future_boxes"] for m in batch.meta]
        self._val["fail"] += [not p.ok for p in preds]
        for p in preds:
            if not p.ok:
                self.decode_failures[p.reason] = self.decode_failures.get(p.reason, 0) + 1

    def on_validation_epoch_end(self) -> None:
        if not self._val.get("l2"):
            return
        l2 = np.concatenate(self._val["l2"])  # [N, 4]: error at 0.5, 1.0, 1.5, 2.0 s
        cv = np.concatenate(self._val["l2_cv"])
        for i, t in enumerate(("0.5s", "1s", "1.5s", "2s")):  # both nuScenes conventions (metrics.open_loop)
            self.log(f"val/l2_{t}", l2_at(l2, i + 1, "uniad"))  # UniAD: the error at t
            self.log(f"val/l2_stp3_{t}", l2_at(l2, i + 1, "stp3"))  # ST-P3 / VAD: the mean up to t
        self.log("val/l2_avg", float(l2.mean()), prog_bar=True)
        self.log("val/l2_cv_avg", float(cv.mean()))
        self.log("val/l2_ratio_to_cv", float(l2.mean() / max(cv.mean(), 1e-6)))
        # the manoeuvres closed loop hinges on, where the all-sample average hides them
        masks = manoeuvre_masks(np.concatenate(self._val["gt"]), np.concatenate(self._val["speed"]))
        for name, mask in masks.items():
            self.log(f"val/{name}_samples", float(mask.sum()))
            if mask.any():
                self.log(f"val/l2_{name}", float(l2[mask].mean()))
                self.log(f"val/l2_{name}_ratio_to_cv", float(l2[mask].mean() / max(cv[mask].mean(), 1e-6)))
        if self._val["boxes"] and len(self._val["boxes"]) == len(l2):  # every sample has its agents' boxes
            rates = collision_rates(np.concatenate(self._val["pred"]), np.concatenate(self._val["gt"]),
                                    self._val["boxes"], dt=self.model.cfg.actions.dt)
            for name, value in rates.items():  # col_<t>: UniAD; col_stp3_<t>: ST-P3 (metrics.open_loop)
                self.log(f"val/{name}", value)
        self.log("val/decode_failures", float(np.sum(self._val["fail"])))
        self.log("val/samples", float(len(l2)))

    def configure_optimizers(self):
        params = [p for p in self.model.parameters() if p.requires_grad]
        decay = [p for p in params if p.ndim >= 2]
        no_decay = [p for p in params if p.ndim < 2]
        opt = torch.optim.AdamW(
            [{"params": decay, "weight_decay": self.optim.weight_decay},
             {"params": no_decay, "weight_decay": 0.0}],
            lr=self.optim.lr, betas=tuple(self.optim.betas))
        warm, total, floor = self.optim.warmup_steps, self.total_steps, self.optim.min_lr_ratio

        def schedule(step: int) -> float:
            if step < warm:
                return (step + 1) / warm
            p = min(1.0, (step - warm) / max(1, total - warm))
            return floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * p))

        sched = torch.optim.lr_scheduler.LambdaLR(opt, schedule)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}
