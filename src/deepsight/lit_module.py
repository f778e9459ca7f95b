"""The thin LightningModule: losses in, logs and optimizer out. The model is plain nn.Module
code in deepsight.model; this file only wires it to Lightning."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import lightning as L
import numpy as np
import torch

from deepsight.conventions import SCENE_FLAGS, constant_velocity
from deepsight.data.scene_facts import HAZARDS
from deepsight.geometry import plan_speed
from deepsight.metrics.open_loop import collision_flags, l2_errors
from deepsight.metrics.validation import HazardValidation, OpenLoopValidation
from deepsight.model.processor import FLAG_HEADS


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
        # into the checkpoint, not the loggers: the tokenizer record is megabytes (the loggers
        # get the run's resolved config instead, deepsight.train.build_loggers)
        self.save_hyperparameters({"model_config": model_config, "tokenizer": tokenizer,
                                   "optim": {**asdict(optim), "betas": list(optim.betas)},
                                   "total_steps": int(total_steps), "inputs": inputs or {}, "decode_val": decode_val},
                                  logger=False)
        if model is None:
            from deepsight.model.run import build_model

            model = build_model(model_config, tokenizer)
        self.model = model
        self.optim = optim
        self.total_steps = max(1, total_steps)
        self.decode_val = decode_val
        self.val_open_loop = OpenLoopValidation(dt=model.cfg.actions.dt)  # gathered across ranks under DDP
        self.decode_failures: dict[str, int] = {}  # reason -> count, of the last validation
        self.start_step = 0  # > 0 when the run resumed from a checkpoint
        # the flag heads' balanced accuracy per flag: head name -> its metric (logged as
        # val/<head>_bacc_<flag>)
        flags = {"hazard": HAZARDS, "scene": SCENE_FLAGS}
        self.val_flags = torch.nn.ModuleDict({name: HazardValidation(flags[name]) for name, (switch, _) in
                                              FLAG_HEADS.items() if getattr(model.cfg.model, switch)})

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
        self.val_open_loop.reset()
        self.decode_failures = {}
        for metric in self.val_flags.values():
            metric.reset()

    def validation_step(self, batch: Any, batch_idx: int) -> None:
        out = self.model(batch)
        bs = batch.batch_size
        self.log("val/loss", out.loss, batch_size=bs, sync_dist=True)
        for name, value in out.losses.items():
            self.log(f"val/loss_{name}", value, batch_size=bs, sync_dist=True)
        for head, metric in self.val_flags.items():
            metric.update(getattr(out, f"{head}_logits"), getattr(batch, FLAG_HEADS[head][1]))
        if not self.decode_val:
            return
        preds = self.model.predict(batch)
        gt = batch.waypoints.detach().cpu().numpy()  # [B, T, 2]
        pred = np.stack([p.waypoints for p in preds])
        speed = batch.speed.cpu().numpy()
        boxed = bool(batch.meta) and all("future_boxes" in m for m in batch.meta)
        flags = collision_flags(pred, gt, [m["future_boxes"] for m in batch.meta]) if boxed else None
        self.val_open_loop.update(l2_errors(pred, gt), l2_errors(constant_velocity(speed, gt.shape[1], self.model.cfg.actions.dt), gt), gt, speed,
                                  sum(not p.ok for p in preds), flags)
        for p in preds:
            if not p.ok:
                self.decode_failures[p.reason] = self.decode_failures.get(p.reason, 0) + 1
        if preds[0].speed is not None:  # model.speed_head: its speed and the plan's against the label's
            dt = self.model.cfg.actions.dt
            label = plan_speed(batch.waypoints.detach().float().cpu(), dt)
            head = torch.tensor([p.speed for p in preds])
            self.log("val/speed_mae_head", (head - label).abs().mean(), batch_size=bs, sync_dist=True)
            self.log("val/speed_mae_plan", (plan_speed(torch.from_numpy(pred).float(), dt) - label).abs().mean(),
                     batch_size=bs, sync_dist=True)

    def on_validation_epoch_end(self) -> None:
        for head, metric in self.val_flags.items():
            if metric.update_count:
                for name, value in metric.compute().items():  # nan where val shows one class only
                    self.log(f"val/{head}_bacc_{name}", value)
        if not self.val_open_loop.update_count:
            return
        for name, value in self.val_open_loop.compute().items():  # every rank's samples (torchmetrics)
            self.log(f"val/{name}", value, prog_bar=name == "l2_avg")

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
