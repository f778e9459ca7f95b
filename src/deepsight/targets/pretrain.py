"""Pretrain the embedded world-target encoders once, and cache them on disk.

    python -m deepsight.targets.pretrain world=dinov3     # DINO self-distillation of a small DINOv3
    python -m deepsight.targets.pretrain world=vae        # the VQ-VAE baseline tokenizer

Both train on the clips' target images (`world.view` / `world.source`: the BEV renders by
default). The result goes to `<world.cache_dir>/encoders/<kind>-<key>/`, where the key covers
the encoder config (architecture and training settings) and the data (every clip's
fingerprint), and is reused by `build_target_encoder` from then on. The folder holds the
weights (DINOv3: `save_pretrained` format, loaded like the real weights), `report.json`
(loss curve, held-out checks) and the per-step log `csv/metrics.csv`, and is written whole
or not at all (temp folder + rename). The training itself is a LightningModule fitted by a
Lightning Trainer (`deepsight.targets.pretrain_modules`).

Held-out checks, on clips kept out of training: DINOv3: k-NN and linear probes on the CLS
token (vehicles in view, 0/1/2/3+; road ahead bends left/straight/right) against the
majority class, balanced chance and the same network at random init; VQ-VAE: reconstruction
MSE / PSNR against the mean-image baseline, and codebook usage.
"""

from __future__ import annotations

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
from deepsight.targets.base import resize_batch, stable_hash
from deepsight.targets.cache import NotPreparedError, clip_fingerprint
from deepsight.targets.config import WorldTargetConfig, world_target_config
from deepsight.targets.dinov3 import DinoV3EncoderConfig, DinoV3Target
from deepsight.targets.pretrain_modules import DinoPretraining, VQVAEPretraining, fit_pretraining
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


def scan_clips(clips_dir: str | Path | None, view: ViewConfig) -> list[Clip]:
    """Every usable clip under `clips_dir` (read as `view.clip_format`, with the camera
    folders of `view.folders`); rejected folders are counted in the log."""
    camera = view.camera
    if not clips_dir:
        raise ValueError("world.encoder.pretrain.clips is not set: pretraining needs a folder of clips")
    root = Path(clips_dir)
    if not root.is_dir() or not any(root.iterdir()):
        raise FileNotFoundError(f"{root}: no clips to pretrain the target encoder on; collect them first "
                                f"({COLLECT}) or point world.encoder.pretrain.clips at a clips folder")
    scan = find_clips(root, cameras=view.folders, fmt=view.clip_format)
    for path, why in scan.rejected:
        log.warning("pretraining skips %s: %s", path, why)
    if scan.rejected:
        log.warning("pretraining skips %d of %d clip folders in %s (reasons above)", len(scan.rejected),
                    len(scan.rejected) + len(scan.clips), root)
    if not scan.clips:
        raise FileNotFoundError(f"{root}: none of its {len(scan.rejected)} folders is a usable clip with "
                                f"camera/{camera} images")
    return scan.clips


def data_fingerprint(clips: list[Clip], folders: tuple[str, ...]) -> str:
    return stable_hash([[c.name, clip_fingerprint(c.path, ("anno", *(f"camera/{f}" for f in folders)))]
                        for c in clips])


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

def train_dino(cfg: DinoV3EncoderConfig, images: np.ndarray,
               progress: bool = True, log_dir: Path | None = None) -> tuple[DINOv3ViTModel, list[dict[str, float]]]:
    """DINO pretraining (`DinoPretraining`, fitted by a Lightning Trainer): the EMA teacher
    backbone and the per-step history."""
    module = fit_pretraining(DinoPretraining(cfg, images), log_dir, progress)
    return module.teacher, module.history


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

def train_vqvae(cfg: VQVAEConfig, images: np.ndarray, progress: bool = True,
                log_dir: Path | None = None) -> tuple[VQVAE, list[dict[str, float]]]:
    """VQ-VAE pretraining (`VQVAEPretraining`, fitted by a Lightning Trainer): the model in
    eval mode and the per-step history."""
    module = fit_pretraining(VQVAEPretraining(cfg, images), log_dir, progress)
    return module.model.eval(), module.history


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
                       "data": data_fingerprint(clips, view.folders), "format": 1})
    return spec.cache_dir / "encoders" / f"{enc.kind}-{key}"


def ensure_encoder(spec: WorldTargetConfig, force: bool = False, progress: bool = True,
                   require: bool = False) -> Path:
    """The cached encoder folder for this config and data, pretraining it if needed
    (not with `require` or world.encoder.require_cached: then a NotPreparedError)."""
    enc = spec.encoder
    clips = scan_clips(enc.pretrain.clips, spec.view)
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
    """Train, evaluate, and write the encoder folder atomically (weights, report.json and
    the Trainer's per-step log, csv/metrics.csv). Returns the report."""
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
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        if dino:
            teacher, history = train_dino(enc, renders.images[train_mask], progress, log_dir=tmp)
            trained = DinoV3Target(teacher, enc.image_size, enc.batch_size)
            report["probe"] = dino_probe(trained, DinoV3Target.from_config(enc), renders, p.holdout)
        else:
            model, history = train_vqvae(enc, renders.images[train_mask], progress, log_dir=tmp)
            trained = VQVAETarget(model, enc.batch_size)
            report["eval"] = vq_eval(trained, renders.images[test_mask], renders.images[train_mask])
        report["seconds"] = time.perf_counter() - t0
        report["history"] = history
        report["loss_curve"] = loss_curve(history)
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
    # a primary config with a data group (train.yaml) says how its clips are read
    spec = world_target_config(cfg.world, theta_offset=float(OmegaConf.select(cfg, "data.theta_offset", default=0.0)),
                               clip_format=str(OmegaConf.select(cfg, "data.format", default="embedded")))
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
