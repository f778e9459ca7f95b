"""deepsight.bench.anno on a clip in the real Bench2Drive format (tests/b2d_clip_fixture.py)."""

from __future__ import annotations

import pytest

from deepsight.bench.anno import main
from deepsight.data.clips import ClipError
from tests.b2d_clip_fixture import write_b2d_clip


def test_anno_bench_times_every_frame_of_the_named_clips(tmp_path, capsys):
    a = write_b2d_clip(tmp_path, "Accident_Town03_Route1_Weather0", frames=12, images=False)
    b = write_b2d_clip(tmp_path, "HardBreakRoute_Town01_Route2_Weather3", frames=9, images=False)
    (a / "anno" / "00005.json.gz").unlink()  # a frame missing in between: a bad frame of the audit
    tm = main([str(a), str(b), "--repeat", "2"])
    assert tm.frames == 2 * (11 + 9) and tm.bad_frames == 2
    assert tm.boxes == 6 * tm.frames  # the fixture's six boxes per frame; only extra ego boxes are dropped
    assert min(tm.cold_s, tm.warm_s, tm.convert_s) > 0
    out = capsys.readouterr().out
    assert out.startswith("2 clip(s), 40 frame reads, 6.0 boxes per frame; 2 reads of bad frames not timed")
    assert "(a) cold read + convert" in out and "1.000 of (a)" in out and "(c) conversion alone" in out


def test_anno_bench_names_a_folder_that_is_not_a_clip(tmp_path):
    with pytest.raises(ClipError, match="no anno/ folder"):
        main([str(tmp_path)])
