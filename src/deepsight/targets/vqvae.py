"""A small VQ-VAE: the explicit-reconstruction baseline's tokenizer (FSDrive-style targets).

Conv encoder (downsample by 2 ** downsamples) -> nearest codebook vector per latent cell
(straight-through gradient, commitment loss, EMA codebook updates, dead-code restarts) ->
conv decoder. World targets are the codebook indices: long [N, T], T = latent cells in
raster order (row-major), e.g. 64 px / 8 = 8 x 8 = 64.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from deepsight.targets.base import (
    ConfigError,
    from_dict,
    hash_weights,
    resize_batch,
    resolve_device,
    stable_hash,
)


@dataclass(frozen=True)
class VQPretrainConfig:
    """VQ-VAE training (mirrors world.encoder.pretrain in conf/world/vae.yaml)."""

    clips: str | None = None  # folder of clips whose BEV renders it trains on
    steps: int = 1500
    batch: int = 32
    lr: float = 1.0e-3
    warmup_steps: int = 50
    restart_every: int = 50  # steps between dead-code restarts
    max_images: int = 4000
    holdout: float = 0.2
    seed: int = 0


@dataclass(frozen=True)
class VQVAEConfig:
    """Mirrors world.encoder in conf/world/vae.yaml."""

    kind: str = "vqvae"
    pretrained: str | None = None  # a folder written by `python -m deepsight.targets.pretrain world=vae`
    image_size: int = 64
    downsamples: int = 3  # 64 px / 2**3 -> 8 x 8 latent grid
    channels: int = 64
    code_dim: int = 32
    codebook_size: int = 256
    commitment: float = 0.25
    ema_decay: float = 0.99
    batch_size: int = 64
    device: str = "auto"  # where encode runs: auto (GPU if any) | cpu | cuda ...
    require_cached: bool = False
    pretrain: VQPretrainConfig = field(default_factory=VQPretrainConfig)

    def __post_init__(self) -> None:
        if self.image_size % (2 ** self.downsamples):
            raise ConfigError(f"world.encoder.image_size {self.image_size} is not divisible by "
                              f"2**downsamples = {2 ** self.downsamples}")
        if not 2 <= self.codebook_size <= 32767:
            raise ConfigError(f"world.encoder.codebook_size {self.codebook_size}: must be 2..32767 (int16 cache)")

    def arch(self) -> dict[str, Any]:
        d = asdict(self)
        for k in ("pretrained", "batch_size", "device", "require_cached"):
            d.pop(k)
        d["pretrain"].pop("clips")
        return d


class ResBlock(nn.Module):
    def __init__(self, ch: int):
        super().__init__()
        self.net = nn.Sequential(nn.ReLU(), nn.Conv2d(ch, ch, 3, padding=1), nn.ReLU(), nn.Conv2d(ch, ch, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.net(x)


class Codebook(nn.Module):
    """Nearest-neighbour quantiser with EMA updates (van den Oord et al. 2017, appendix).

    The codes start at random encoder outputs of the first training batch (random vectors
    far from the data would never be picked), and codes unused since the last restart are
    moved onto random encoder outputs (dead-code restarts), so the codebook stays in use."""

    def __init__(self, size: int, dim: int, decay: float, eps: float = 1e-5):
        super().__init__()
        self.size, self.dim, self.decay, self.eps = size, dim, decay, eps
        self.register_buffer("embed", torch.randn(size, dim) * 0.1)  # [K, C]
        self.register_buffer("cluster_size", torch.ones(size))  # EMA counts
        self.register_buffer("embed_sum", self.embed.clone())  # EMA sums
        self.register_buffer("usage", torch.zeros(size))  # picks since the last restart
        self.register_buffer("initialised", torch.tensor(False))

    def indices(self, z: torch.Tensor) -> torch.Tensor:
        """z [M, C] -> nearest code per row [M]."""
        d = z.pow(2).sum(1, keepdim=True) - 2 * z @ self.embed.t() + self.embed.pow(2).sum(1)[None]
        return d.argmin(1)

    def forward(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """z [B, C, h, w] -> (straight-through quantised [B, C, h, w], codes [B, h, w], commit loss)."""
        b, c, h, w = z.shape
        flat = z.permute(0, 2, 3, 1).reshape(-1, c)  # [M, C]
        if self.training and not bool(self.initialised):
            self._reset(torch.arange(self.size), flat.detach())
            self.initialised.fill_(True)
        idx = self.indices(flat)
        q = self.embed[idx]
        if self.training:
            self._ema_update(flat.detach(), idx)
        commit = F.mse_loss(flat, q.detach())
        q = flat + (q - flat).detach()  # straight-through: decoder gradients reach the encoder
        return q.view(b, h, w, c).permute(0, 3, 1, 2), idx.view(b, h, w), commit

    @torch.no_grad()
    def _ema_update(self, flat: torch.Tensor, idx: torch.Tensor) -> None:
        counts = torch.bincount(idx, minlength=self.size).type(flat.dtype)  # [K]
        sums = torch.zeros_like(self.embed).index_add_(0, idx, flat)  # [K, C]
        self.usage.add_(counts)
        self.cluster_size.mul_(self.decay).add_(counts, alpha=1 - self.decay)
        self.embed_sum.mul_(self.decay).add_(sums, alpha=1 - self.decay)
        n = self.cluster_size.sum()
        size = (self.cluster_size + self.eps) / (n + self.size * self.eps) * n  # Laplace smoothing
        self.embed.copy_(self.embed_sum / size[:, None])

    @torch.no_grad()
    def _reset(self, codes: torch.Tensor, flat: torch.Tensor) -> None:
        pick = flat[torch.randint(len(flat), (len(codes),), device=flat.device)]
        self.embed[codes] = pick
        self.embed_sum[codes] = pick
        self.cluster_size[codes] = 1.0

    @torch.no_grad()
    def restart_dead(self, flat: torch.Tensor) -> int:
        """Move the codes unused since the last call onto random rows of `flat` [M, C] (this
        batch's encoder outputs); returns how many moved."""
        dead = (self.usage == 0).nonzero().squeeze(1)
        if dead.numel():
            self._reset(dead, flat)
        self.usage.zero_()
        return int(dead.numel())


class VQVAE(nn.Module):
    def __init__(self, cfg: VQVAEConfig):
        super().__init__()
        self.cfg = cfg
        ch = cfg.channels
        enc: list[nn.Module] = [nn.Conv2d(3, ch, 4, stride=2, padding=1)]
        for _ in range(cfg.downsamples - 1):
            enc += [nn.ReLU(), nn.Conv2d(ch, ch, 4, stride=2, padding=1)]
        enc += [ResBlock(ch), ResBlock(ch), nn.ReLU(), nn.Conv2d(ch, cfg.code_dim, 1)]
        self.encoder = nn.Sequential(*enc)
        self.codebook = Codebook(cfg.codebook_size, cfg.code_dim, cfg.ema_decay)
        dec: list[nn.Module] = [nn.Conv2d(cfg.code_dim, ch, 3, padding=1), ResBlock(ch), ResBlock(ch)]
        for _ in range(cfg.downsamples - 1):
            dec += [nn.ReLU(), nn.ConvTranspose2d(ch, ch, 4, stride=2, padding=1)]
        dec += [nn.ReLU(), nn.ConvTranspose2d(ch, 3, 4, stride=2, padding=1)]
        self.decoder = nn.Sequential(*dec)

    @property
    def grid(self) -> int:
        return self.cfg.image_size // 2 ** self.cfg.downsamples

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """x [B, 3, S, S] in [-0.5, 0.5] -> recon, codes [B, h, w], losses."""
        z = self.encoder(x)  # [B, C, h, w]
        q, codes, commit = self.codebook(z)
        recon = self.decoder(q)
        rec = F.mse_loss(recon, x)
        return {"recon": recon, "codes": codes, "z": z, "rec_loss": rec, "commit_loss": commit,
                "loss": rec + self.cfg.commitment * commit}

    def decode_codes(self, codes: torch.Tensor) -> torch.Tensor:
        """codes [B, T] -> images [B, 3, S, S] in [-0.5, 0.5]."""
        g = self.grid
        q = self.codebook.embed[codes.view(-1, g, g)].permute(0, 3, 1, 2)
        return self.decoder(q)


def images_to_input(images: np.ndarray, size: int) -> torch.Tensor:
    """uint8 [N, H, W, 3] -> float [N, 3, size, size] in [-0.5, 0.5]."""
    x = resize_batch(images, size)
    return torch.from_numpy(np.ascontiguousarray(x)).permute(0, 3, 1, 2).float() / 255.0 - 0.5


class VQVAETarget:
    """A frozen VQ-VAE as a world-target encoder: uint8 [N, H, W, 3] -> long [N, T] codes."""

    kind = "codes"

    def __init__(self, model: VQVAE, batch_size: int = 64, source: str = "", device: str = "cpu"):
        self.device = resolve_device(device)
        self.model = model.eval().requires_grad_(False).to(self.device)
        self.cfg = model.cfg
        self.codebook_size = self.cfg.codebook_size
        self.tokens_per_frame = model.grid ** 2
        self.batch_size = int(batch_size)
        self.source = source
        self._fingerprint: str | None = None

    @torch.no_grad()
    def encode(self, images: np.ndarray) -> torch.Tensor:
        x = images_to_input(images, self.cfg.image_size)
        out = []
        for i in range(0, len(x), self.batch_size):
            z = self.model.encoder(x[i:i + self.batch_size].to(self.device))  # [B, C, h, w]
            flat = z.permute(0, 2, 3, 1).reshape(-1, z.shape[1])
            out.append(self.model.codebook.indices(flat).view(len(z), -1).cpu())  # [B, T] row-major
        return torch.cat(out).long()

    @torch.no_grad()
    def decode(self, codes: torch.Tensor) -> np.ndarray:
        """long [N, T] -> uint8 [N, S, S, 3] (S = image_size)."""
        x = self.model.decode_codes(codes.long().to(self.device)).cpu()
        return ((x + 0.5).clamp(0, 1) * 255).round().byte().permute(0, 2, 3, 1).numpy()

    def fingerprint(self) -> str:
        if self._fingerprint is None:
            self._fingerprint = stable_hash({"model": "vqvae", "config": self.cfg.arch(),
                                             "weights": hash_weights(self.model)})
        return self._fingerprint

    def save(self, path: Path) -> None:
        """config.json + weights.pt (the folder form the cache and world.encoder.pretrained use)."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        (path / "config.json").write_text(json.dumps(asdict(self.cfg), indent=1))
        torch.save(self.model.state_dict(), path / "weights.pt")

    @classmethod
    def load(cls, path: str | Path, batch_size: int = 64, device: str = "cpu") -> VQVAETarget:
        path = Path(path)
        if not (path / "config.json").is_file() or not (path / "weights.pt").is_file():
            raise FileNotFoundError(f"{path}: not a saved VQ-VAE (needs config.json and weights.pt)")
        cfg = from_dict(VQVAEConfig, json.loads((path / "config.json").read_text()), str(path / "config.json"))
        model = VQVAE(cfg)
        model.load_state_dict(torch.load(path / "weights.pt", map_location="cpu", weights_only=True))
        return cls(model, batch_size, source=str(path), device=device)
