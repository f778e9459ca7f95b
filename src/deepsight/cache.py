"""Content keys and atomic per-item tensor files: what every cache of frozen outputs shares.

- `stable_hash(obj)`: short digest of a JSON-able description (a cache key).
- `hash_weights(module)`: digest of a module's parameters and buffers.
- `clip_fingerprint(clip_dir, subdirs)`: changes when the clip's frames change.
- `TensorStore(root, key_parts)`: one folder per key, one `.pt` file per item (a clip) named
  by the item and its fingerprint; written atomically (temp file + rename, so a crash never
  leaves a half file under the final name); a stale version of an item is removed when the
  new one is written. A file that cannot be read is an error (`CacheError`) that names it
  and how to rebuild it: deleting that file makes the next run recompute only that clip.
  (We do not silently rebuild: a corrupt file after atomic writes means a disk problem or a
  hand edit, which a person should see.)

Used by the world-target cache (deepsight.targets.cache) and the frozen vision-tower cache
(deepsight.data.vision_cache).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import torch

from deepsight.atomic import atomic_path, write_text_atomic


class CacheError(RuntimeError):
    """A cache file that cannot be used; the message names it and the fix."""


class NotPreparedError(FileNotFoundError):
    """A cached artifact that a run asked to find prepared (`require_prepared=true`) is
    missing; the message names it (the training CLI adds the command that makes it)."""


def stable_hash(obj: Any, n: int = 16) -> str:
    """A short hex digest of a JSON-able object that does not depend on dict order."""
    blob = json.dumps(obj, sort_keys=True, default=str, separators=(",", ":")).encode()
    return hashlib.blake2b(blob, digest_size=16).hexdigest()[:n]


def hash_weights(module: torch.nn.Module) -> str:
    """Digest of every parameter and buffer (names, dtypes, shapes and bytes)."""
    h = hashlib.blake2b(digest_size=16)
    for name, t in sorted(module.state_dict().items()):
        t = t.detach().cpu().contiguous().reshape(-1)
        h.update(f"{name}:{t.dtype}:{tuple(t.shape)}".encode())
        h.update(t.view(torch.uint8).numpy().tobytes())  # byte view works for bf16 too
    return h.hexdigest()


def clip_fingerprint(clip_dir: Path, subdirs: Iterable[str] = ("anno",), mtimes: bool = True) -> str:
    """Digest of the clip's frame files (names, sizes and, with `mtimes`, modification
    times) in `subdirs`, and of meta.json. Without mtimes a copied clip keeps its
    fingerprint (the CoT cache uses that: copying data must not pay for re-annotation)."""
    clip_dir = Path(clip_dir)
    entries: list[Any] = []
    for sub in subdirs:
        d = clip_dir / sub
        files = sorted(os.scandir(d), key=lambda e: e.name) if d.is_dir() else []
        stats = [(e.name, e.stat().st_size, e.stat().st_mtime_ns if mtimes else 0) for e in files if e.is_file()]
        entries.append([sub, len(stats), stats])
    meta = clip_dir / "meta.json"
    if meta.is_file():
        st = meta.stat()
        entries.append(["meta.json", st.st_size, st.st_mtime_ns if mtimes else 0])
    return stable_hash(entries)


def atomic_save(obj: Any, path: Path) -> None:
    """torch.save to `path`, atomically."""
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


class TensorStore:
    """Per-item tensor files under `root/<prefix>-<key>/`; `key_parts` is written beside them
    (manifest.json) so a person can see what a key folder holds."""

    def __init__(self, root: Path, key_parts: dict[str, Any], prefix: str = "cache"):
        self.key = stable_hash(key_parts)
        self.dir = Path(root) / f"{prefix}-{self.key}"
        self.key_parts = key_parts
        self._manifest_written = False

    def path(self, item: str, fingerprint: str) -> Path:
        return self.dir / f"{item}-{fingerprint}.pt"

    def load(self, item: str, fingerprint: str, mmap: bool = True) -> dict[str, torch.Tensor] | None:
        """The item's tensors, or None when this version is not cached. mmap: large files are
        paged in on use instead of read whole."""
        p = self.path(item, fingerprint)
        if not p.is_file():
            return None
        try:
            data = torch.load(p, map_location="cpu", weights_only=True, mmap=mmap)
            if not isinstance(data, dict):
                raise TypeError(f"holds a {type(data).__name__}, not a dict of tensors")
            return data
        except Exception as e:  # any unreadable file: say which and how to rebuild
            raise CacheError(f"{p}: corrupt cache file ({type(e).__name__}: {e}). Rebuild it: "
                             f"rm '{p}' and rerun the same command (only this item is recomputed)") from e

    def save(self, item: str, fingerprint: str, tensors: dict[str, torch.Tensor]) -> Path:
        p = self.path(item, fingerprint)
        if not self._manifest_written:
            self.dir.mkdir(parents=True, exist_ok=True)
            m = self.dir / "manifest.json"
            if not m.is_file():
                write_text_atomic(m, json.dumps(self.key_parts, indent=1, sort_keys=True, default=str))
            self._manifest_written = True
        atomic_save(tensors, p)
        for old in p.parent.glob(f"{Path(item).name}-*.pt"):  # older versions of this item
            if old != p and old.name[len(Path(item).name) + 1:-3].isalnum():
                old.unlink(missing_ok=True)
        return p
