"""Atomic file writes: a reader (or a crash) sees the old file or the whole new one, never
half of it. One mechanism for every writer: a temp file in the target's folder (same
filesystem, so the rename is atomic), renamed over the target when writing succeeded and
removed when it did not. Parallel writers of one file (sweep jobs, route workers) each
get their own temp name; the last rename wins with a whole file.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def atomic_path(path: str | Path, mode: int = 0o644) -> Iterator[Path]:
    """Yields a temp path to write; on leaving, it replaces `path` (with `mode`, as a
    shared cache is read by others) or, after an error, is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, mode)  # mkstemp makes it private
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def _jsonable(x: Any) -> Any:
    if hasattr(x, "item"):  # numpy / torch scalars
        return x.item()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def write_json_atomic(path: str | Path, data: Any, indent: int | None = 2, **dumps: Any) -> None:
    """JSON (numpy scalars and Paths converted) to `path`, atomically."""
    write_text_atomic(path, json.dumps(data, indent=indent, default=_jsonable, **dumps))
