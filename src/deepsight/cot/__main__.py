"""python -m deepsight.cot CLIPS_DIR [--annotator scene|chat] [--cot adaptive] [--workers N]
                          [--stride K] [--out FILE] [--conf-dir DIR] [--quiet] [OVERRIDE ...]

Annotates every clip under CLIPS_DIR (a clip folder, or a folder of clip folders) with the
adaptive-CoT pipeline and prints the report. Settings come from conf/cot/<--cot>.yaml
composed with conf/paths/default.yaml (Hydra's compose API, so `${paths.cache}` resolves
as in training); OVERRIDE items use Hydra syntax, e.g. `cot.chat.url=http://gpu:8000/v1
cot.chat.model=Qwen3-VL-235B-A22B-Instruct cot.max_chars=200 paths.root=/data`.
Exit status: 0 done, 1 done but some frames failed in the annotator (re-run retries only
those: successful frames are cached), 2 bad input or configuration.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from deepsight.cot.annotators import MissingSceneLabelsError, display_url
from deepsight.cot.pipeline import (
    ANNOTATORS,
    CotConfig,
    annotate_clips,
    cache_key,
    make_annotator,
)
from deepsight.data.clips import FORMATS, Clip, find_clips, open_clip

CONF_DIR = Path(__file__).resolve().parents[3] / "conf"


def compose_cot(name: str = "adaptive", overrides: list[str] | None = None, conf_dir: Path = CONF_DIR) -> CotConfig:
    """conf/cot/<name>.yaml under the paths group, with Hydra overrides, as a CotConfig."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if not (conf_dir / "cot" / f"{name}.yaml").is_file():
        raise FileNotFoundError(f"{conf_dir}/cot/{name}.yaml: no such cot config (use --conf-dir)")
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(str(conf_dir.resolve()), version_base="1.3"):
            cfg = compose(overrides=["+paths=default", f"+cot={name}", *(overrides or [])])
    finally:
        GlobalHydra.instance().clear()
    return CotConfig.from_dict(cfg.cot)


def clips_under(root: Path, fmt: str = "embedded") -> tuple[list[Clip], list[tuple[Path, str]]]:
    """(clips, rejected folders with the reason): root itself when it is a clip; read as
    `fmt` (data.format)."""
    if (root / "anno").is_dir():
        return [open_clip(root, fmt=fmt)], []
    scan = find_clips(root, fmt=fmt)
    return scan.clips, scan.rejected


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deepsight.cot", description=__doc__.split("\n\n")[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("clips", type=Path, help="a clip folder or a folder of clip folders (Bench2Drive layout)")
    ap.add_argument("--annotator", choices=sorted(ANNOTATORS), help="overrides cot.annotator")
    ap.add_argument("--cot", default="adaptive", help="config name under conf/cot/ (default adaptive)")
    ap.add_argument("--workers", type=int, help="parallel annotator calls (overrides cot.workers)")
    ap.add_argument("--stride", type=int, default=1, help="annotate every K-th frame (default 1: all)")
    ap.add_argument("--out", type=Path, help="write the report (and every failed frame) as JSON here")
    ap.add_argument("--conf-dir", type=Path, default=CONF_DIR, help=f"config root (default {CONF_DIR})")
    ap.add_argument("--format", choices=FORMATS, default="embedded",
                    help="as data.format (bench2drive: a downloaded set, its compass turned into yaw)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. cot.chat.url=http://host:8000/v1")
    a = ap.parse_intermixed_args(argv)
    try:
        cfg = compose_cot(a.cot, a.overrides, a.conf_dir)
        if a.annotator or a.workers:
            cfg = dataclasses.replace(cfg, annotator=a.annotator or cfg.annotator, workers=a.workers or cfg.workers)
        if not cfg.enabled:
            print(f"cot={a.cot} has enabled: false: nothing to annotate")
            return 0
        if a.stride < 1:
            raise ValueError(f"--stride must be >= 1, got {a.stride}")
        clips, rejected = clips_under(a.clips, a.format)
        for folder, why in rejected:
            print(f"left out {folder.name}: {why}")
        if not clips:
            raise FileNotFoundError(f"{a.clips}: no clip folders inside ({len(rejected)} rejected)")
        frames = None if a.stride == 1 else [(c, f) for c in clips for f in range(0, c.frames, a.stride)]
        annotator = make_annotator(cfg)
        index = annotate_clips(clips, annotator, Path(cfg.cache_dir), frames, cfg.workers,
                               max_chars=cfg.max_chars, on_reject=cfg.on_reject, filter_cfg=cfg.filter,
                               history_s=cfg.history_s, progress=not a.quiet)
    except (MissingSceneLabelsError, ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    report = index.report
    print(f"{len(clips)} clips, annotator {annotator!r}, cache {Path(cfg.cache_dir) / cache_key(annotator)}")
    print(report.format())
    if a.out:
        shown = dataclasses.asdict(cfg)
        shown["chat"]["url"] = display_url(cfg.chat.url)  # a URL may embed credentials
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps({"config": shown, "clips": [str(c.path) for c in clips],
                                     "report": report.to_dict()}, indent=2))
        print(f"wrote {a.out}")
    if report.annotator_errors:
        print(f"{sum(report.annotator_errors.values())} frames failed in the annotator: re-run to retry them",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
