"""The target encoders' pretraining as LightningModules, fitted by a Lightning Trainer.

`DinoPretraining` (DINO self-distillation with iBOT and KoLeo, for the embedded DINOv3) and
`VQVAEPretraining` (the FSDrive-style VQ-VAE baseline) hold exactly the steps the earlier
hand-written loops took (same seeds, same draws, same figures): manual optimization,
because each step sets its own learning rate (and DINO's EMA momentum, its frozen
prototypes and its teacher update) from the step index. A step draws its batch from the
images the module holds with the module's own generator, so the data loader only counts
steps. `fit_pretraining` runs one with a CSV logger into the folder it is given.

Why not `lightly`: its DINOLoss centres the teacher with an EMA only and has no Sinkhorn-
Knopp centring (DINOv3's, `CentredTeacher(mode="sinkhorn")`, our default) and no masked-
patch term on the same teacher outputs; taking it would change what the encoders learn, so
the few lines of loss stay here, written from the papers.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
import torch.nn.functional as F
from lightning.pytorch.callbacks import Callback
from lightning.pytorch.loggers import CSVLogger
from tqdm import tqdm
from transformers import DINOv3ViTModel

from deepsight.targets.base import IMAGENET_MEAN, IMAGENET_STD
from deepsight.targets.dinov3 import DinoHead, DinoV3EncoderConfig
from deepsight.targets.vqvae import VQVAE, VQVAEConfig, images_to_input


def random_crops(x: torch.Tensor, out: int, scale: tuple[float, float], rotate_deg: float,
                 g: torch.Generator) -> torch.Tensor:
    """Random resized, slightly rotated crops: [B, 3, S, S] -> [B, 3, out, out] (one affine
    grid_sample; outside pixels are black like the warp's fill)."""
    b = x.shape[0]
    area = torch.empty(b).uniform_(scale[0], scale[1], generator=g)
    ratio = torch.empty(b).uniform_(math.log(3 / 4), math.log(4 / 3), generator=g).exp()
    w, h = (area * ratio).sqrt().clamp(max=1), (area / ratio).sqrt().clamp(max=1)
    cx = (torch.rand(b, generator=g) * 2 - 1) * (1 - w)
    cy = (torch.rand(b, generator=g) * 2 - 1) * (1 - h)
    a = (torch.rand(b, generator=g) * 2 - 1) * math.radians(rotate_deg)
    theta = torch.stack([torch.stack([w * a.cos(), -h * a.sin(), cx], 1),
                         torch.stack([w * a.sin(), h * a.cos(), cy], 1)], 1)  # [B, 2, 3]
    grid = F.affine_grid(theta, [b, 3, out, out], align_corners=False)
    return F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=False)


def colour_jitter(x: torch.Tensor, g: torch.Generator, s: float = 0.3) -> torch.Tensor:
    """Brightness, contrast, saturation and a per-channel tint (the weather looks), noise."""
    b = x.shape[0]

    def u(lo: float, hi: float, c: int = 1) -> torch.Tensor:
        return torch.empty(b, c, 1, 1).uniform_(lo, hi, generator=g)

    x = x * u(1 - s, 1 + s)
    m = x.mean((1, 2, 3), keepdim=True)
    x = (x - m) * u(1 - s, 1 + s) + m
    grey = x.mean(1, keepdim=True)
    x = (x - grey) * u(1 - s, 1 + s) + grey
    x = x * u(0.92, 1.08, 3)
    x = x + torch.randn(x.shape, generator=g) * 0.02 * (torch.rand(b, 1, 1, 1, generator=g) < 0.5)
    return x.clamp(0, 1)


def _normalise(x: torch.Tensor) -> torch.Tensor:
    return (x - torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)) / torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)


def _cosine(step: int, steps: int, warmup: int, base: float, final: float = 0.0) -> float:
    if step < warmup:
        return base * (step + 1) / warmup
    p = (step - warmup) / max(1, steps - warmup)
    return final + (base - final) * 0.5 * (1 + math.cos(math.pi * p))


# ----------------------------------------------------------------------------- DINO

class CentredTeacher(torch.nn.Module):
    """Teacher targets, centred then sharpened (low temperature, against collapse to uniform).
    Centring (against collapse to one prototype): "ema" subtracts an EMA of the teacher's mean
    output (DINO); "sinkhorn" makes the batch's assignments equipartitioned over the
    prototypes with a few Sinkhorn-Knopp iterations (DINOv2 / DINOv3)."""

    def __init__(self, out_dim: int, temp: float, momentum: float, mode: str = "sinkhorn", iters: int = 3):
        super().__init__()
        if mode not in ("ema", "sinkhorn"):
            raise ValueError(f"world.encoder.pretrain.centering={mode!r}: must be ema or sinkhorn")
        self.temp, self.momentum, self.mode, self.iters = temp, momentum, mode, iters
        self.register_buffer("center", torch.zeros(1, out_dim))

    @torch.no_grad()
    def forward(self, logits: torch.Tensor) -> torch.Tensor:  # [M, K] -> probs [M, K]
        if self.mode == "ema":
            probs = F.softmax((logits - self.center) / self.temp, dim=-1)
            self.center.mul_(self.momentum).add_(logits.mean(0, keepdim=True), alpha=1 - self.momentum)
            return probs
        q = torch.exp((logits - logits.max()) / self.temp).t()  # [K, M]
        k, m = q.shape
        q /= q.sum()
        for _ in range(self.iters):
            q /= q.sum(1, keepdim=True) * k  # each prototype gets 1/K of the batch
            q /= q.sum(0, keepdim=True) * m  # each sample is one distribution
        return (q * m).t()


def dino_loss(student: list[torch.Tensor], teacher: list[torch.Tensor], temp: float) -> torch.Tensor:
    """Mean CE(teacher view i, student view j) over i != j; globals come first in `student`."""
    terms = [-(tp * F.log_softmax(s / temp, dim=-1)).sum(-1).mean()
             for i, tp in enumerate(teacher) for j, s in enumerate(student) if i != j]
    return torch.stack(terms).mean()


def koleo_loss(x: torch.Tensor) -> torch.Tensor:
    """KoLeo spreading term (DINOv2): -mean log distance to the nearest other feature [B, D]."""
    x = F.normalize(x, dim=-1)
    d = torch.cdist(x, x) + torch.eye(len(x)) * 1e9  # [B, B], self excluded
    return -torch.log(d.min(1).values + 1e-8).mean()


def _patch_mask(b: int, patches: int, g: torch.Generator, ratio: tuple[float, float]) -> torch.Tensor:
    """Per image a random share in `ratio` of its patches masked (iBOT); bool [B, P]."""
    r = torch.empty(b, 1).uniform_(ratio[0], ratio[1], generator=g)
    return torch.rand(b, patches, generator=g) < r


class _Steps(torch.utils.data.Dataset):
    """Step indices: each pretraining step draws its own batch (see the module docstring)."""

    def __init__(self, steps: int) -> None:
        self.steps = steps

    def __len__(self) -> int:
        return self.steps

    def __getitem__(self, i: int) -> int:
        return i


class _Pretraining(L.LightningModule):
    desc = "pretraining"  # the progress bar's label

    def __init__(self, steps: int) -> None:
        super().__init__()
        self.automatic_optimization = False  # each step sets its own lr (see the module docstring)
        self.steps = steps
        self.history: list[dict[str, float]] = []

    def _keep_rng(self) -> None:
        """Call at the end of __init__: the global RNG as the models' init left it. The
        models draw from it while training (DINOv3's RoPE jitter, the VQ codebook), and
        the Trainer's data loader draws a seed first, so step 0 puts it back: the steps see
        the stream the plain loop gave them."""
        self._rng_after_init = torch.get_rng_state()

    def on_train_batch_start(self, batch: Any, batch_idx: int) -> None:
        if batch_idx == 0:
            torch.set_rng_state(self._rng_after_init)

    def train_dataloader(self) -> torch.utils.data.DataLoader:
        return torch.utils.data.DataLoader(_Steps(self.steps), batch_size=None)

    def _record(self, row: dict[str, float]) -> None:
        self.history.append(row)
        self.log_dict({f"pretrain/{k}": float(v) for k, v in row.items() if k != "step"}, on_step=True,
                      on_epoch=False, prog_bar=False, batch_size=1)


class DinoPretraining(_Pretraining):
    """DINO self-distillation of the CLS token over multi-crop views, plus (DINOv2/v3 style)
    iBOT masked-patch distillation, which trains the patch tokens that are most of each world
    target, and a KoLeo term that spreads the CLS features. `teacher` is the EMA teacher
    backbone, the encoder that is kept."""

    desc = "DINO pretraining"

    def __init__(self, cfg: DinoV3EncoderConfig, images: np.ndarray) -> None:
        super().__init__(cfg.pretrain.steps)
        p = self.p = cfg.pretrain
        self.cfg = cfg
        torch.manual_seed(p.seed)
        self.g = torch.Generator().manual_seed(p.seed)
        self.student = DINOv3ViTModel(cfg.vit_config()).train()
        self.heads = torch.nn.ModuleDict({"cls": DinoHead(cfg.hidden_size, p.out_dim, p.head_hidden, p.bottleneck),
                                          "patch": DinoHead(cfg.hidden_size, p.out_dim, p.head_hidden, p.bottleneck)})
        # the teacher's heads stay in train mode: their BatchNorm uses the batch's statistics
        self.teacher, self.t_heads = copy.deepcopy(self.student).eval(), copy.deepcopy(self.heads)
        self.teacher.requires_grad_(False)
        self.t_heads.requires_grad_(False)
        self.cls_teacher = CentredTeacher(p.out_dim, p.teacher_temp, p.center_momentum, p.centering)
        self.patch_teacher = CentredTeacher(p.out_dim, p.teacher_temp, p.center_momentum, p.centering)
        self.params = [q for q in (*self.student.parameters(), *self.heads.parameters()) if q.requires_grad]
        self.data = torch.from_numpy(images).permute(0, 3, 1, 2)  # uint8 [N, 3, S, S] (not a buffer: not saved)
        self._keep_rng()

    def configure_optimizers(self) -> torch.optim.Optimizer:
        decay = [q for q in self.params if q.ndim >= 2 and q.shape[0] > 1]
        no_decay = [q for q in self.params if not (q.ndim >= 2 and q.shape[0] > 1)]  # biases, norms, tokens
        return torch.optim.AdamW([{"params": decay, "weight_decay": self.p.weight_decay},
                                  {"params": no_decay, "weight_decay": 0.0}], lr=self.p.lr)

    def training_step(self, batch: Any, batch_idx: int) -> None:
        p, cfg, g, step = self.p, self.cfg, self.g, int(batch_idx)
        self.teacher.eval()  # Lightning put every submodule in train mode
        opt = self.optimizers().optimizer
        lr = _cosine(step, p.steps, p.warmup_steps, p.lr, p.lr * 0.01)
        for group in opt.param_groups:
            group["lr"] = lr
        m = 1 - (1 - p.momentum) * (math.cos(math.pi * step / p.steps) + 1) / 2  # cosine -> 1
        reg, n_patch = cfg.registers, (cfg.image_size // cfg.patch_size) ** 2
        x = self.data[torch.randint(len(self.data), (p.batch,), generator=g)].float() / 255  # [B, 3, S, S]
        glob = torch.cat([_normalise(colour_jitter(random_crops(x, cfg.image_size, p.global_scale,
                                                                p.rotate_deg, g), g)) for _ in range(2)])
        loc = torch.cat([_normalise(colour_jitter(random_crops(x, p.local_size, p.local_scale,
                                                               p.rotate_deg, g), g)) for _ in range(p.local_crops)])
        mask = _patch_mask(len(glob), n_patch, g, p.mask_ratio) if p.ibot_weight > 0 else None
        s_glob = self.student(pixel_values=glob, bool_masked_pos=mask).last_hidden_state  # [2B, 1+R+P, D]
        s_loc = self.student(pixel_values=loc).last_hidden_state[:, 0]  # [LB, D]
        with torch.no_grad():
            t_glob = self.teacher(pixel_values=glob).last_hidden_state  # [2B, 1+R+P, D]
            t_prob = self.cls_teacher(self.t_heads["cls"](t_glob[:, 0]))  # [2B, K]
        s_cls = self.heads["cls"](torch.cat([s_glob[:, 0], s_loc]))  # [(2+L)B, K]
        loss_dino = dino_loss(list(s_cls.chunk(2 + p.local_crops)), list(t_prob.chunk(2)), p.student_temp)
        loss_koleo = torch.stack([koleo_loss(c) for c in s_glob[:, 0].chunk(2)]).mean()
        loss = loss_dino + p.koleo_weight * loss_koleo
        loss_ibot = torch.zeros(())
        if mask is not None and int(mask.sum()) >= 2:  # BatchNorm in the head needs 2+ rows
            with torch.no_grad():
                t_patch = self.patch_teacher(self.t_heads["patch"](t_glob[:, 1 + reg:][mask]))  # [M, K]
            s_patch = self.heads["patch"](s_glob[:, 1 + reg:][mask])
            loss_ibot = -(t_patch * F.log_softmax(s_patch / p.student_temp, -1)).sum(-1).mean()
            loss = loss + p.ibot_weight * loss_ibot
        opt.zero_grad(set_to_none=True)
        self.manual_backward(loss)
        torch.nn.utils.clip_grad_norm_(self.params, 3.0)
        if step < p.freeze_last_layer_steps:  # DINO: keep prototypes fixed while the rest settles
            for h in self.heads.values():
                for q in h.last.parameters():
                    q.grad = None
        opt.step()
        with torch.no_grad():
            for ps, pt in zip((*self.student.parameters(), *self.heads.parameters()),
                              (*self.teacher.parameters(), *self.t_heads.parameters()), strict=True):
                pt.mul_(m).add_(ps.detach(), alpha=1 - m)
            mean_prob = t_prob.mean(0)
        self._record({"step": step, "loss": loss.item(), "dino": loss_dino.item(), "ibot": loss_ibot.item(),
                      "koleo": loss_koleo.item(), "lr": lr, "momentum": m,
                      # sharp per sample (low) yet spread over prototypes (high): not collapsed
                      "teacher_entropy": float(-(t_prob * t_prob.clamp_min(1e-12).log()).sum(-1).mean()),
                      "batch_entropy": float(-(mean_prob * mean_prob.clamp_min(1e-12).log()).sum())})


class VQVAEPretraining(_Pretraining):
    """Reconstruction + commitment loss; EMA codebook; dead codes restarted every few steps."""

    desc = "VQ-VAE pretraining"

    def __init__(self, cfg: VQVAEConfig, images: np.ndarray) -> None:
        super().__init__(cfg.pretrain.steps)
        p = self.p = cfg.pretrain
        torch.manual_seed(p.seed)
        self.g = torch.Generator().manual_seed(p.seed)
        self.model = VQVAE(cfg).train()
        self.data = images_to_input(images, cfg.image_size)  # [N, 3, S, S] (not a buffer: not saved)
        self.restarted = 0
        self._keep_rng()

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.Adam(self.model.parameters(), lr=self.p.lr)

    def training_step(self, batch: Any, batch_idx: int) -> None:
        p, step = self.p, int(batch_idx)
        opt = self.optimizers().optimizer
        for group in opt.param_groups:
            group["lr"] = _cosine(step, p.steps, p.warmup_steps, p.lr, p.lr * 0.05)
        x = self.data[torch.randint(len(self.data), (p.batch,), generator=self.g)]
        out = self.model(x)
        opt.zero_grad(set_to_none=True)
        self.manual_backward(out["loss"])
        opt.step()
        if p.restart_every and (step + 1) % p.restart_every == 0 and step < 0.9 * p.steps:
            z = out["z"].detach()
            self.restarted += self.model.codebook.restart_dead(z.permute(0, 2, 3, 1).reshape(-1, z.shape[1]))
        self._record({"step": step, "loss": out["loss"].item(), "rec": out["rec_loss"].item(),
                      "commit": out["commit_loss"].item(), "codes_in_batch": int(out["codes"].unique().numel()),
                      "restarted": self.restarted})


class _Bar(Callback):
    """The step bar on stderr, as the plain loop had it (Lightning's bars write to stdout,
    where the pretraining CLI prints the encoder folder)."""

    def __init__(self, desc: str, total: int) -> None:
        self.desc, self.total = desc, total

    def on_train_start(self, trainer: L.Trainer, module: _Pretraining) -> None:
        self.bar = tqdm(total=self.total, desc=self.desc, unit="step")

    def on_train_batch_end(self, trainer: L.Trainer, module: _Pretraining, *args: Any) -> None:
        self.bar.update(1)
        self.bar.set_postfix(loss=f"{module.history[-1]['loss']:.3f}", refresh=False)

    def on_train_end(self, trainer: L.Trainer, module: _Pretraining) -> None:
        self.bar.close()


def fit_pretraining(module: _Pretraining, log_dir: Path | None = None, progress: bool = True) -> _Pretraining:
    """Fit `module` for its steps on the CPU (where the loops always ran; the encoders are
    small), logging each step's figures to `<log_dir>/csv/metrics.csv` when given."""
    logger = CSVLogger(str(log_dir), name="csv", version="") if log_dir is not None else False
    bar = [_Bar(module.desc, module.steps)] if progress else []
    trainer = L.Trainer(accelerator="cpu", devices=1, precision="32-true", max_steps=module.steps, max_epochs=1,
                        logger=logger, callbacks=bar, enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False, num_sanity_val_steps=0, limit_val_batches=0,
                        log_every_n_steps=1)
    trainer.fit(module)
    return module
