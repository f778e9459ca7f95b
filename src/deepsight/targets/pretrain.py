"""Pretrain the embedded world-target encoders once, and cache them on disk.

    python -m deepsight.targets.pretrain world=dinov3     # DINO self-distillation of a small DINOv3
    python -m deepsight.targets.pretrain world=vae        # the VQ-VAE baseline tokenizer

Both train on the clips' target images (`world.view` / `world.source`: the BEV renders by
default). The result goes to `<world.cache_dir>/encoders/<kind>-<key>/`, where the key covers
the encoder config (architecture and training settings) and the data (every clip's
fingerprint), and is reused by `build_target_encoder` from then on. The folder holds the
weights (DINOv3: `save_pretrained` format, loaded like the real weights), `report.json`
(loss curve, held-out checks) and is written whole or not at all (temp folder + rename).

Held-out checks, on clips kept out of training: DINOv3: k-NN and linear probes on the CLS
token (vehicles in view, 0/1/2/3+; road ahead bends left/straight/right) against the
majority class, balanced chance and the same network at random init; VQ-VAE: reconstruction
MSE / PSNR against the mean-image baseline, and codebook usage.
"""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import math
import os
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from omegaconf import OmegaConf
from tqdm import tqdm
from transformers import DINOv3ViTModel

from deepsight.conventions import EMERGENCY_CLASS, VEHICLE
from deepsight.data.clips import Clip, find_clips
from deepsight.targets.base import IMAGENET_MEAN, IMAGENET_STD, resize_batch, stable_hash
from deepsight.targets.cache import NotPreparedError, clip_fingerprint
from deepsight.targets.config import WorldTargetConfig, world_target_config
from deepsight.targets.dinov3 import DinoHead, DinoV3EncoderConfig, DinoV3Target
from deepsight.targets.views import TargetViews, ViewConfig, ViewError
from deepsight.targets.vqvae import VQVAE, VQVAEConfig, VQVAETarget, images_to_input

log = logging.getLogger(__name__)
DONE = "report.json"  # written last: a folder without it is not a finished encoder
COLLECT = "python -m deepsight.sim.collect"


def command(spec: WorldTargetConfig) -> str:
    return f"python -m deepsight.targets.pretrain world={spec.name}"


# ----------------------------------------------------------------------------- data

@dataclass
class Renders:
    """Training images of the target encoder, with probe labels."""

    images: np.ndarray  # uint8 [N, S, S, 3]
    clip: np.ndarray  # int [N]: index into `clips`
    labels: dict[str, np.ndarray]  # probe task -> int [N], -1 where unknown
    clips: list[str]
    vehicle_cells: np.ndarray | None = None  # int [N, P]: a vehicle in patch p (BEV with bev_semantic)


def scan_clips(clips_dir: str | Path | None, camera: str) -> list[Clip]:
    """Every usable clip under `clips_dir`; rejected folders are counted in the log."""
    if not clips_dir:
        raise ValueError("world.encoder.pretrain.clips is not set: pretraining needs a folder of clips")
    root = Path(clips_dir)
    if not root.is_dir() or not any(root.iterdir()):
        raise FileNotFoundError(f"{root}: no clips to pretrain the target encoder on; collect them first "
                                f"({COLLECT}) or point world.encoder.pretrain.clips at a clips folder")
    scan = find_clips(root, cameras=(camera,))
    for path, why in scan.rejected:
        log.warning("pretraining skips %s: %s", path, why)
    if scan.rejected:
        log.warning("pretraining skips %d of %d clip folders in %s (reasons above)", len(scan.rejected),
                    len(scan.rejected) + len(scan.clips), root)
    if not scan.clips:
        raise FileNotFoundError(f"{root}: none of its {len(scan.rejected)} folders is a usable clip with "
                                f"camera/{camera} images")
    return scan.clips


def data_fingerprint(clips: list[Clip], camera: str) -> str:
    return stable_hash([[c.name, clip_fingerprint(c.path, ("anno", f"camera/{camera}"))] for c in clips])


def load_renders(clips: list[Clip], view: ViewConfig, max_images: int, size: int, grid: int = 0) -> Renders:
    """Up to `max_images` frames spread evenly over all clips, resized to `size` px. With
    `grid` (patches per side) and BEV class maps, also which patches hold a vehicle."""
    views = TargetViews(view)
    cells = grid > 0 and view.view == "bev" and all((c.path / "camera" / "bev_semantic").is_dir() for c in clips)
    pairs = [(ci, t) for ci, c in enumerate(clips) for t in range(c.frames)]
    if len(pairs) > max_images:
        pairs = [pairs[int(i * len(pairs) / max_images)] for i in range(max_images)]
    images, vehicles, bend, occupied = [], [], [], []
    for ci, t in tqdm(pairs, desc="loading renders", unit="img", leave=False):
        img = views.image(clips[ci], t, -1)
        images.append(resize_batch(img[None], size)[0])
        vehicles.append(_vehicles_in_view(views, clips[ci], t, img.shape[:2]))
        bend.append(_road_bend(views, clips[ci], t))
        if cells:
            occupied.append(_vehicle_cells(clips[ci].image("bev_semantic", t), grid))
    return Renders(np.stack(images), np.array([ci for ci, _ in pairs]),
                   {"vehicles_in_view": np.array(vehicles), "road_bend": np.array(bend)}, [c.name for c in clips],
                   np.stack(occupied) if cells else None)


def _vehicle_cells(ids: np.ndarray, grid: int) -> np.ndarray:
    """Which of the grid x grid patches (row-major, as the ViT orders them) hold vehicle or
    emergency-vehicle pixels: int [grid * grid]."""
    h, w = (ids.shape[0] // grid) * grid, (ids.shape[1] // grid) * grid
    c = np.isin(ids[:h, :w], (VEHICLE, EMERGENCY_CLASS)).reshape(grid, h // grid, grid, w // grid)
    return c.any(axis=(1, 3)).reshape(-1).astype(np.int64)


def _vehicles_in_view(views: TargetViews, clip: Clip, t: int, shape: tuple[int, int]) -> int:
    """Vehicles whose centre is inside the image's ground area: 0, 1, 2, 3 (3+); -1 unknown."""
    boxes = clip.anno(t).get("bounding_boxes")
    if not boxes:
        return -1
    x, y, yaw = views.pose(clip, t)
    c, s = math.cos(yaw), math.sin(yaw)
    if views.cfg.view == "bev":
        try:
            g = views.geometry(clip, shape)
        except ViewError:
            return -1
        fwd = (g.ego_row * g.meters_per_pixel, (shape[0] - g.ego_row) * g.meters_per_pixel)
        side = (g.ego_col * g.meters_per_pixel, (shape[1] - g.ego_col) * g.meters_per_pixel)
    n = 0
    for b in boxes[1:]:
        if b.get("class") != "vehicle":
            continue
        dx, dy = b["location"][0] - x, b["location"][1] - y
        ex, ey = c * dx + s * dy, -s * dx + c * dy
        if views.cfg.view == "bev":
            n += -fwd[1] < ex < fwd[0] and -side[0] < ey < side[1]
        else:  # front camera: 70 degree FoV, up to 50 m
            n += 0 < ex < 50 and abs(ey) < ex * math.tan(math.radians(35))
    return min(n, 3)


def _road_bend(views: TargetViews, clip: Clip, t: int) -> int:
    """Heading change over the next 2 s: 0 left, 1 straight, 2 right; -1 near the clip end."""
    if t + 20 >= clip.frames:
        return -1
    d = views.pose(clip, t + 20)[2] - views.pose(clip, t)[2]
    d = math.atan2(math.sin(d), math.cos(d))
    return 0 if d < -0.15 else 2 if d > 0.15 else 1  # yaw grows turning right (y right of x)


def split_holdout(renders: Renders, fraction: float) -> tuple[np.ndarray, np.ndarray, str]:
    """Boolean train/held-out masks: by clip when there are 2+ clips, else the last frames."""
    n_clips = len(renders.clips)
    if n_clips >= 2:
        order = sorted(range(n_clips), key=lambda i: hashlib.sha1(renders.clips[i].encode()).hexdigest())
        held = set(order[:max(1, round(n_clips * fraction))])
        test = np.isin(renders.clip, list(held))
        how = f"{len(held)} of {n_clips} clips held out"
    else:
        n = len(renders.images)
        test = np.arange(n) >= n - max(1, round(n * fraction))
        how = "one clip: its last frames held out"
    return ~test, test, how


# ----------------------------------------------------------------------------- augmentations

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


def train_dino(cfg: DinoV3EncoderConfig, images: np.ndarray,
               progress: bool = True) -> tuple[DINOv3ViTModel, list[dict[str, float]]]:
    """DINO self-distillation of the CLS token over multi-crop views, plus (DINOv2/v3 style)
    iBOT masked-patch distillation, which trains the patch tokens that are most of each world
    target, and a KoLeo term that spreads the CLS features. Returns the EMA teacher backbone
    and the per-step history."""
    p = cfg.pretrain
    torch.manual_seed(p.seed)
    g = torch.Generator().manual_seed(p.seed)
    student = DINOv3ViTModel(cfg.vit_config()).train()
    heads = torch.nn.ModuleDict({"cls": DinoHead(cfg.hidden_size, p.out_dim, p.head_hidden, p.bottleneck),
                                 "patch": DinoHead(cfg.hidden_size, p.out_dim, p.head_hidden, p.bottleneck)})
    # the teacher's heads stay in train mode: their BatchNorm uses the batch's statistics
    teacher, t_heads = copy.deepcopy(student).eval(), copy.deepcopy(heads)
    teacher.requires_grad_(False)
    t_heads.requires_grad_(False)
    cls_teacher = CentredTeacher(p.out_dim, p.teacher_temp, p.center_momentum, p.centering)
    patch_teacher = CentredTeacher(p.out_dim, p.teacher_temp, p.center_momentum, p.centering)
    params = [q for q in (*student.parameters(), *heads.parameters()) if q.requires_grad]
    decay = [q for q in params if q.ndim >= 2 and q.shape[0] > 1]
    no_decay = [q for q in params if not (q.ndim >= 2 and q.shape[0] > 1)]  # biases, norms, tokens
    opt = torch.optim.AdamW([{"params": decay, "weight_decay": p.weight_decay},
                             {"params": no_decay, "weight_decay": 0.0}], lr=p.lr)
    data = torch.from_numpy(images).permute(0, 3, 1, 2)  # uint8 [N, 3, S, S]
    reg, n_patch = cfg.registers, (cfg.image_size // cfg.patch_size) ** 2
    history: list[dict[str, float]] = []
    bar = tqdm(range(p.steps), desc="DINO pretraining", unit="step", disable=not progress)
    for step in bar:
        lr = _cosine(step, p.steps, p.warmup_steps, p.lr, p.lr * 0.01)
        for group in opt.param_groups:
            group["lr"] = lr
        m = 1 - (1 - p.momentum) * (math.cos(math.pi * step / p.steps) + 1) / 2  # cosine -> 1
        x = data[torch.randint(len(data), (p.batch,), generator=g)].float() / 255  # [B, 3, S, S]
        glob = torch.cat([_normalise(colour_jitter(random_crops(x, cfg.image_size, p.global_scale,
                                                                p.rotate_deg, g), g)) for _ in range(2)])
        loc = torch.cat([_normalise(colour_jitter(random_crops(x, p.local_size, p.local_scale,
                                                               p.rotate_deg, g), g)) for _ in range(p.local_crops)])
        mask = _patch_mask(len(glob), n_patch, g, p.mask_ratio) if p.ibot_weight > 0 else None
        s_glob = student(pixel_values=glob, bool_masked_pos=mask).last_hidden_state  # [2B, 1+R+P, D]
        s_loc = student(pixel_values=loc).last_hidden_state[:, 0]  # [LB, D]
        with torch.no_grad():
            t_glob = teacher(pixel_values=glob).last_hidden_state  # [2B, 1+R+P, D]
            t_prob = cls_teacher(t_heads["cls"](t_glob[:, 0]))  # [2B, K]
        s_cls = heads["cls"](torch.cat([s_glob[:, 0], s_loc]))  # [(2+L)B, K]
        loss_dino = dino_loss(list(s_cls.chunk(2 + p.local_crops)), list(t_prob.chunk(2)), p.student_temp)
        loss_koleo = torch.stack([koleo_loss(c) for c in s_glob[:, 0].chunk(2)]).mean()
        loss = loss_dino + p.koleo_weight * loss_koleo
        loss_ibot = torch.zeros(())
        if mask is not None and int(mask.sum()) >= 2:  # BatchNorm in the head needs 2+ rows
            with torch.no_grad():
                t_patch = patch_teacher(t_heads["patch"](t_glob[:, 1 + reg:][mask]))  # [M, K]
            s_patch = heads["patch"](s_glob[:, 1 + reg:][mask])
            loss_ibot = -(t_patch * F.log_softmax(s_patch / p.student_temp, -1)).sum(-1).mean()
            loss = loss + p.ibot_weight * loss_ibot
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 3.0)
        if step < p.freeze_last_layer_steps:  # DINO: keep prototypes fixed while the rest settles
            for h in heads.values():
                for q in h.last.parameters():
                    q.grad = None
        opt.step()
        with torch.no_grad():
            for ps, pt in zip((*student.parameters(), *heads.parameters()),
                              (*teacher.parameters(), *t_heads.parameters()), strict=True):
                pt.mul_(m).add_(ps.detach(), alpha=1 - m)
            mean_prob = t_prob.mean(0)
        history.append({"step": step, "loss": loss.item(), "dino": loss_dino.item(), "ibot": loss_ibot.item(),
                        "koleo": loss_koleo.item(), "lr": lr, "momentum": m,
                        # sharp per sample (low) yet spread over prototypes (high): not collapsed
                        "teacher_entropy": float(-(t_prob * t_prob.clamp_min(1e-12).log()).sum(-1).mean()),
                        "batch_entropy": float(-(mean_prob * mean_prob.clamp_min(1e-12).log()).sum())})
        bar.set_postfix(loss=f"{history[-1]['loss']:.3f}", refresh=False)
    return teacher, history


def knn_predict(train_x: torch.Tensor, train_y: np.ndarray, test_x: torch.Tensor, k: int = 20) -> np.ndarray:
    """Majority vote of the k most cosine-similar training features."""
    a, b = F.normalize(train_x.float(), dim=-1), F.normalize(test_x.float(), dim=-1)
    nn_idx = (b @ a.t()).topk(min(k, len(a)), dim=1).indices.numpy()  # [M, k]
    classes = int(train_y.max()) + 1
    return np.array([np.bincount(v, minlength=classes).argmax() for v in train_y[nn_idx]])


def linear_predict(train_x: torch.Tensor, train_y: np.ndarray, test_x: torch.Tensor, steps: int = 300,
                   weight_decay: float = 1e-3) -> np.ndarray:
    """Logistic regression on standardised features (full-batch Adam): the linear probe."""
    mu, sd = train_x.float().mean(0), train_x.float().std(0) + 1e-6
    a, b = (train_x.float() - mu) / sd, (test_x.float() - mu) / sd
    classes = int(train_y.max()) + 1
    torch.manual_seed(0)
    lin = torch.nn.Linear(a.shape[1], classes)
    opt = torch.optim.Adam(lin.parameters(), lr=0.01)
    y = torch.from_numpy(train_y).long()
    with torch.enable_grad():
        for _ in range(steps):
            loss = F.cross_entropy(lin(a), y) + weight_decay * lin.weight.pow(2).sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        return lin(b).argmax(1).numpy()


def accuracies(pred: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(accuracy, balanced accuracy = mean recall over the classes present in y)."""
    return float((pred == y).mean()), float(np.mean([(pred[y == c] == c).mean() for c in np.unique(y)]))


def dino_probe(teacher: DinoV3Target, random_init: DinoV3Target, renders: Renders, holdout: float) -> dict[str, Any]:
    """k-NN and linear probes on the CLS token, trained on the training clips' renders and
    scored on the held-out clips', per task: the trained encoder against the same network at
    random init, the majority class and balanced chance (1 / classes)."""
    train, test, how = split_holdout(renders, holdout)
    out: dict[str, Any] = {"split": how, "train_images": int(train.sum()), "test_images": int(test.sum()), "tasks": {}}
    feats = {"trained": teacher.encode(renders.images), "random_init": random_init.encode(renders.images)}
    cls = {name: f[:, 0] for name, f in feats.items()}  # [N, D]
    for task, y in renders.labels.items():
        tr, te = train & (y >= 0), test & (y >= 0)
        r: dict[str, Any] = {"unlabelled": int((y < 0).sum())}
        if tr.sum() < 5 or te.sum() < 5 or len(np.unique(y[tr])) < 2:
            r["skipped"] = f"too few labelled images ({int(tr.sum())} train, {int(te.sum())} test) or one class"
            out["tasks"][task] = r
            continue
        for name, f in cls.items():
            r[f"{name}_knn"] = accuracies(knn_predict(f[tr], y[tr], f[te]), y[te])
            r[f"{name}_linear"] = accuracies(linear_predict(f[tr], y[tr], f[te]), y[te])
        r["majority_acc"] = float((y[te] == np.bincount(y[tr]).argmax()).mean())
        r["chance_balanced"] = 1 / len(np.unique(y[te]))
        r["test_class_counts"] = np.bincount(y[te], minlength=int(y.max()) + 1).tolist()
        out["tasks"][task] = r
    if renders.vehicle_cells is not None:  # patch tokens: is there a vehicle in this patch?
        y = renders.vehicle_cells  # [N, P]
        r = {"test_class_counts": np.bincount(y[test].ravel(), minlength=2).tolist()}
        if len(np.unique(y[train])) < 2 or len(np.unique(y[test])) < 2:
            r["skipped"] = "no vehicle patches in the training or held-out renders"
        else:
            for name, f in feats.items():
                p = f[:, 1:]  # [N, P, D]
                r[f"{name}_linear"] = accuracies(linear_predict(p[train].flatten(0, 1), y[train].ravel(),
                                                                p[test].flatten(0, 1)), y[test].ravel())
            r["majority_acc"] = float((y[test] == 0).mean())
            r["chance_balanced"] = 0.5
        out["patch_tasks"] = {"vehicle_in_patch": r}
    return out


# ----------------------------------------------------------------------------- VQ-VAE

def train_vqvae(cfg: VQVAEConfig, images: np.ndarray, progress: bool = True) -> tuple[VQVAE, list[dict[str, float]]]:
    """Reconstruction + commitment loss; EMA codebook; dead codes restarted every few steps."""
    p = cfg.pretrain
    torch.manual_seed(p.seed)
    g = torch.Generator().manual_seed(p.seed)
    model = VQVAE(cfg).train()
    opt = torch.optim.Adam(model.parameters(), lr=p.lr)
    data = images_to_input(images, cfg.image_size)  # [N, 3, S, S]
    history: list[dict[str, float]] = []
    bar = tqdm(range(p.steps), desc="VQ-VAE pretraining", unit="step", disable=not progress)
    restarted = 0
    for step in bar:
        for group in opt.param_groups:
            group["lr"] = _cosine(step, p.steps, p.warmup_steps, p.lr, p.lr * 0.05)
        x = data[torch.randint(len(data), (p.batch,), generator=g)]
        out = model(x)
        opt.zero_grad(set_to_none=True)
        out["loss"].backward()
        opt.step()
        if p.restart_every and (step + 1) % p.restart_every == 0 and step < 0.9 * p.steps:
            z = out["z"].detach()
            restarted += model.codebook.restart_dead(z.permute(0, 2, 3, 1).reshape(-1, z.shape[1]))
        used = int(out["codes"].unique().numel())
        history.append({"step": step, "loss": out["loss"].item(), "rec": out["rec_loss"].item(),
                        "commit": out["commit_loss"].item(), "codes_in_batch": used, "restarted": restarted})
        bar.set_postfix(rec=f"{history[-1]['rec']:.4f}", codes=used, refresh=False)
    return model.eval(), history


def vq_eval(target: VQVAETarget, images: np.ndarray, train_images: np.ndarray) -> dict[str, Any]:
    """Held-out reconstruction error (pixels in [0, 1]) and codebook usage."""
    x = images_to_input(images, target.cfg.image_size) + 0.5  # [N, 3, S, S] in [0, 1]
    codes = target.encode(images)  # [N, T]
    recon = torch.from_numpy(target.decode(codes)).permute(0, 3, 1, 2).float() / 255
    mse = float(F.mse_loss(recon, x))
    mean_img = (images_to_input(train_images, target.cfg.image_size) + 0.5).mean(0, keepdim=True)
    counts = torch.bincount(codes.flatten(), minlength=target.codebook_size).float()
    prob = counts / counts.sum()
    return {"test_images": len(images), "mse": mse, "psnr_db": float(10 * math.log10(1 / max(mse, 1e-12))),
            "mse_mean_image_baseline": float(F.mse_loss(mean_img.expand_as(x), x)),
            "codes_used": int((counts > 0).sum()), "codebook_size": target.codebook_size,
            "perplexity": float(torch.exp(-(prob[prob > 0] * prob[prob > 0].log()).sum()))}


# ----------------------------------------------------------------------------- cache + entry

def encoder_dir(spec: WorldTargetConfig, clips: list[Clip]) -> Path:
    """`<cache_dir>/encoders/<kind>-<key>`: key = encoder config + image source + data."""
    enc, view = spec.encoder, spec.view
    key = stable_hash({"arch": enc.arch(), "images": view.image_settings(),
                       "data": data_fingerprint(clips, view.camera), "format": 1})
    return spec.cache_dir / "encoders" / f"{enc.kind}-{key}"


def ensure_encoder(spec: WorldTargetConfig, force: bool = False, progress: bool = True,
                   require: bool = False) -> Path:
    """The cached encoder folder for this config and data, pretraining it if needed
    (not with `require` or world.encoder.require_cached: then a NotPreparedError)."""
    enc = spec.encoder
    clips = scan_clips(enc.pretrain.clips, spec.view.camera)
    out = encoder_dir(spec, clips)
    if (out / DONE).is_file() and not force:
        return out
    if enc.require_cached or require:
        raise NotPreparedError(
            f"no cached {enc.kind} target encoder for this config and these {len(clips)} clips "
            f"(expected {out}); run `{command(spec)}` first, or set world.encoder.require_cached=false")
    # a warning, not info: it takes minutes, and plain scripts show warnings without set-up
    log.warning("no cached %s target encoder at %s: pretraining it now on %d clips (this is what `%s` does)",
                enc.kind, out, len(clips), command(spec))
    pretrain(spec, clips, out, progress=progress)
    return out


def pretrain(spec: WorldTargetConfig, clips: list[Clip], out: Path, progress: bool = True) -> dict[str, Any]:
    """Train, evaluate, and write the encoder folder atomically. Returns the report."""
    enc, p = spec.encoder, spec.encoder.pretrain
    t0 = time.perf_counter()
    dino = isinstance(enc, DinoV3EncoderConfig)
    size = enc.image_size * 2 if dino else enc.image_size  # DINO crops from 2x: sharper local views
    grid = enc.image_size // enc.patch_size if dino else 0
    renders = load_renders(clips, spec.view, p.max_images, size, grid)
    train_mask, test_mask, how = split_holdout(renders, p.holdout)
    report: dict[str, Any] = {"kind": enc.kind, "config": asdict(enc), "clips": len(clips),
                              "images": len(renders.images), "train_images": int(train_mask.sum()),
                              "split": how, "camera": spec.view.camera}
    if dino:
        teacher, history = train_dino(enc, renders.images[train_mask], progress)
        trained = DinoV3Target(teacher, enc.image_size, enc.batch_size)
        report["probe"] = dino_probe(trained, DinoV3Target.from_config(enc), renders, p.holdout)
    else:
        model, history = train_vqvae(enc, renders.images[train_mask], progress)
        trained = VQVAETarget(model, enc.batch_size)
        report["eval"] = vq_eval(trained, renders.images[test_mask], renders.images[train_mask])
    report["seconds"] = time.perf_counter() - t0
    report["history"] = history
    report["loss_curve"] = loss_curve(history)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        if isinstance(trained, DinoV3Target):
            trained.model.save_pretrained(tmp)  # the same format as real DINOv3 weights
        else:
            trained.save(tmp)
        (tmp / DONE).write_text(json.dumps(report, indent=1))
        if out.exists():  # force=true: swap the old folder out
            _replace_dir(tmp, out)
        else:
            try:
                os.replace(tmp, out)
            except OSError:
                if not (out / DONE).is_file():
                    raise
                log.info("another process finished %s first: keeping it", out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    log.info("%s", summary(report))
    return report


def _replace_dir(tmp: Path, out: Path) -> None:
    old = out.with_name(f".{out.name}.{os.getpid()}.old")
    os.replace(out, old)
    os.replace(tmp, out)
    shutil.rmtree(old, ignore_errors=True)


def loss_curve(history: list[dict[str, float]], points: int = 10) -> list[list[float]]:
    """[step, mean loss] over `points` equal spans of training."""
    n = len(history)
    spans = [history[i * n // points:(i + 1) * n // points] for i in range(min(points, n))]
    return [[s[-1]["step"], float(np.mean([h["loss"] for h in s]))] for s in spans if s]


def summary(report: dict[str, Any]) -> str:
    curve = " ".join(f"{loss:.4g}" for _, loss in report["loss_curve"])
    lines = [f"{report['kind']}: {report['images']} images from {report['clips']} clips "
             f"({report['split']}), {report['seconds']:.0f} s; loss by tenths of training: {curve}"]
    if "probe" in report:
        for task, r in report["probe"]["tasks"].items():
            if "skipped" in r:
                lines.append(f"  probe {task}: skipped ({r['skipped']})")
                continue
            lines.append(f"  probe {task} (CLS token, held-out clips; accuracy / balanced accuracy; majority "
                         f"{r['majority_acc']:.3f}, chance {r['chance_balanced']:.3f}; classes {r['test_class_counts']}):")
            for probe in ("knn", "linear"):
                t, rnd = r[f"trained_{probe}"], r[f"random_init_{probe}"]
                lines.append(f"    {probe:6s} trained {t[0]:.3f} / {t[1]:.3f}   random init {rnd[0]:.3f} / {rnd[1]:.3f}")
    for task, r in report.get("probe", {}).get("patch_tasks", {}).items():
        if "skipped" in r:
            lines.append(f"  probe {task}: skipped ({r['skipped']})")
            continue
        t, rnd = r["trained_linear"], r["random_init_linear"]
        lines.append(f"  probe {task} (patch tokens, held-out clips; majority {r['majority_acc']:.3f}, chance "
                     f"{r['chance_balanced']:.3f}; patches {r['test_class_counts']}):")
        lines.append(f"    linear trained {t[0]:.3f} / {t[1]:.3f}   random init {rnd[0]:.3f} / {rnd[1]:.3f}")
    if "eval" in report:
        e = report["eval"]
        lines.append(f"  held-out MSE {e['mse']:.5f} (PSNR {e['psnr_db']:.1f} dB; mean-image baseline "
                     f"{e['mse_mean_image_baseline']:.5f}); codes used {e['codes_used']}/{e['codebook_size']}, "
                     f"perplexity {e['perplexity']:.1f}")
    return "\n".join(lines)


def main(cfg: Any) -> None:
    # a primary config with a data group (train.yaml) gives Bench2Drive's compass offset
    spec = world_target_config(cfg.world, theta_offset=float(OmegaConf.select(cfg, "data.theta_offset", default=0.0)))
    if spec.mode == "none":
        raise SystemExit("world=none has no target encoder to pretrain (choose world=dinov3 or world=vae)")
    if spec.encoder.pretrained:
        print(f"world.encoder.pretrained={spec.encoder.pretrained}: real weights, nothing to pretrain")
        return
    out = ensure_encoder(spec, force=bool(cfg.get("force", False)))
    print(out)
    print(summary(json.loads((out / DONE).read_text())))


def _entry() -> None:
    import hydra

    hydra.main(config_path="../../../conf", config_name="pretrain", version_base="1.3")(main)()


if __name__ == "__main__":
    _entry()
