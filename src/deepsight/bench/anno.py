"""What a Bench2Drive annotation costs per frame, measured in one process on clips you name:

    python -m deepsight.bench.anno CLIP_DIR [CLIP_DIR ...] [--repeat 3]

For every frame of the clips, three ways of getting it, interleaved clip by clip:
    (a) cold: `Bench2DriveClip.anno(frame)` with the raw-record cache cleared (gzip + JSON +
        conversion: the first epoch)
    (b) warm: `anno(frame)` again, the raw record cached (what every later read pays)
    (c) conversion alone: `to_workbench` on the cached raw record (compass -> yaw, parked
        vehicles held, extra ego boxes dropped)
Prints microseconds per frame, boxes per frame, and each figure's ratio to (a): whether
caching the converted record (instead of the raw one) could save anything worth having.
The clips' audit (one scan, cached by `audit_clips` in training) is made before timing.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

from deepsight.data.bench2drive import Bench2DriveClip, open_bench2drive_clip, to_workbench
from deepsight.data.clips import _cached_anno


@dataclass
class AnnoTiming:
    frames: int = 0
    boxes: int = 0
    bad_frames: int = 0  # refused by `anno` (the clips' audit names them): counted, not timed
    cold_s: float = 0.0
    warm_s: float = 0.0
    convert_s: float = 0.0

    def us(self, seconds: float) -> float:
        return 1e6 * seconds / self.frames if self.frames else 0.0


def time_clip(clip: Bench2DriveClip, tm: AnnoTiming) -> None:
    """Add one pass over `clip`'s readable frames to `tm` (bad frames of the audit are skipped
    here because `anno` refuses them; they are counted in the clip's audit, not timed)."""
    clock = time.perf_counter
    audit = clip.scanned()
    frames = [f for f in range(clip.frames) if f not in audit.bad_frames]
    tm.bad_frames += clip.frames - len(frames)
    for f in frames:
        _cached_anno.cache_clear()
        t0 = clock()
        a = clip.anno(f)
        t1 = clock()
        clip.anno(f)
        t2 = clock()
        raw = _cached_anno(str(clip.path / "anno" / f"{f:05d}.json.gz"))
        t3 = clock()
        to_workbench(raw, float(audit.compass.get(f, raw["theta"])), audit.static_pose)
        t4 = clock()
        tm.cold_s += t1 - t0
        tm.warm_s += t2 - t1
        tm.convert_s += t4 - t3
        tm.frames += 1
        tm.boxes += len(a["bounding_boxes"])


def main(argv: list[str] | None = None) -> AnnoTiming:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("clips", nargs="+", type=Path, help="Bench2Drive clip folders (each with anno/)")
    ap.add_argument("--repeat", type=int, default=3, help="passes over the clips (default 3)")
    a = ap.parse_args(argv)
    if a.repeat < 1:
        ap.error(f"--repeat {a.repeat}: must be >= 1")
    clips = [open_bench2drive_clip(p) for p in a.clips]  # a folder that is not a clip fails here, named
    for c in clips:
        c.scanned()
    tm = AnnoTiming()
    for _ in range(a.repeat):
        for c in clips:
            time_clip(c, tm)
    cold = tm.us(tm.cold_s)
    print(f"{len(clips)} clip(s), {tm.frames} frame reads, {tm.boxes / max(tm.frames, 1):.1f} boxes per frame"
          + (f"; {tm.bad_frames} reads of bad frames not timed (see the clips' audit)" if tm.bad_frames else ""))
    for label, s in (("(a) cold read + convert", tm.cold_s), ("(b) warm: cached raw + convert", tm.warm_s),
                     ("(c) conversion alone", tm.convert_s)):
        us = tm.us(s)
        print(f"{label:32s} {us:10.1f} us/frame   {us / cold if cold else 0.0:6.3f} of (a)")
    return tm


if __name__ == "__main__":
    main()
