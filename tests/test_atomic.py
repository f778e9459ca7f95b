"""Atomic writes: the old file or the whole new one, never half, and no temp left behind."""

from __future__ import annotations

import json
import stat

import numpy as np
import pytest

from deepsight.atomic import atomic_path, write_json_atomic, write_text_atomic


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temp(tmp_path):
    f = tmp_path / "sub" / "a.json"
    write_json_atomic(f, {"v": np.float32(1.5), "p": tmp_path})  # numpy scalars, Paths converted
    assert json.loads(f.read_text()) == {"v": 1.5, "p": str(tmp_path)}
    with pytest.raises(RuntimeError), atomic_path(f) as tmp:
        tmp.write_text('{"half":')
        raise RuntimeError("crash mid-write")
    assert json.loads(f.read_text())["v"] == 1.5
    assert sorted(p.name for p in f.parent.iterdir()) == ["a.json"]


def test_the_new_file_is_whole_and_readable_by_others(tmp_path):
    f = tmp_path / "b.txt"
    write_text_atomic(f, "x" * 100_000)
    assert f.read_text() == "x" * 100_000
    assert stat.S_IMODE(f.stat().st_mode) == 0o644
    with pytest.raises(TypeError, match="not JSON serialisable"):
        write_json_atomic(f, {"bad": object()})
    assert f.read_text() == "x" * 100_000
