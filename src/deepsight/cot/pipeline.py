"""Annotate clips, cache the raw text, filter and classify it into per-frame CoT targets.

    index = annotate_clips(clips, SceneLabelAnnotator(), cache_dir)
    index.target(clip, frame)   # the sample's `cot`: None (simple) or the summary text
    index.report                # counts: annotated, cached, kept simple/complex, rejected, ...

Cache: one JSONL per clip at `<cache_dir>/<annotator>-<key>/<clip name>.jsonl`; the key
hashes the annotator's name, version (prompt/template) and fingerprint (its settings,
never a secret). Only the raw text is cached, so filter and classify settings can change
without re-annotating; failed frames are not cached, so a re-run retries exactly those.
The first line holds the clip's fingerprint (anno file names and sizes, meta.json): when
the clip was re-collected, its cache is discarded and the clip re-annotated (counted).
Files are replaced atomically (write to a temporary file, then rename) once per clip.

Rejected or failed frames (`on_reject`):
- `drop` (default): the frame is left out of training. A frame the filter could not read
  says nothing sure about its complexity; giving it the placeholder would teach the model
  "simple" exactly where an annotator stumbled, often a long-tail scene, and bias the
  adaptive trigger toward silence where CoT matters.
- `placeholder`: the frame stays, with `cot=None`, for its trajectory supervision.
Either way the report counts them (`dropped` or `placeholder`).
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from tqdm import tqdm

from deepsight.atomic import atomic_path
from deepsight.cache import NotPreparedError
from deepsight.cache import clip_fingerprint as shared_clip_fingerprint
from deepsight.config import from_dict, schema_node
from deepsight.cot.annotators import (
    Annotator,
    AnnotatorError,
    ChatAnnotator,
    ChatConfig,
    FrameContext,
    SceneLabelAnnotator,
)
from deepsight.cot.format_filter import FilterConfig, check_format, classify
from deepsight.data.clips import Clip, ClipError, open_clip

log = logging.getLogger(__name__)

ON_REJECT = ("drop", "placeholder")
CACHE_FORMAT = 1


@dataclass(frozen=True)
class CotRecord:
    """One frame's outcome. `summary` is the CoT target of a kept complex frame, else None."""

    raw: str | None  # the annotator's text; None when it failed
    complex: bool | None  # None when rejected or failed
    summary: str | None
    kept: bool
    reason: str  # "ok", a format_filter.REASONS code, or "error:<annotator error code>"
    detail: str = ""
    truncated: bool = False
    cached: bool = False


@dataclass
class CotReport:
    """What a run did, frame counts throughout. `complex_fraction` is over kept frames."""

    frames: int = 0
    annotated: int = 0  # annotator calls that returned text
    cached: int = 0  # frames served from the cache
    kept_simple: int = 0
    kept_complex: int = 0
    rejected: dict[str, int] = field(default_factory=dict)  # filter reason -> frames
    annotator_errors: dict[str, int] = field(default_factory=dict)  # error code -> frames
    truncated: int = 0  # complex summaries cut to max_chars
    on_reject: str = "drop"
    dropped: int = 0  # rejected + failed frames left out of training (on_reject=drop)
    placeholder: int = 0  # rejected + failed frames given the placeholder (on_reject=placeholder)
    cache_invalidated: list[str] = field(default_factory=list)  # clips re-annotated: stale cache
    failures: list[dict[str, Any]] = field(default_factory=list)  # {clip, frame, reason, detail}

    @property
    def complex_fraction(self) -> float | None:
        kept = self.kept_simple + self.kept_complex
        return self.kept_complex / kept if kept else None

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "complex_fraction": self.complex_fraction}

    def format(self) -> str:
        frac = self.complex_fraction
        lines = [
            f"frames {self.frames}: annotated {self.annotated}, from cache {self.cached}",
            f"kept simple {self.kept_simple}, kept complex {self.kept_complex}"
            + (f" (complex fraction {100 * frac:.1f}% of kept; paper: CoT on < 30% of frames)" if frac is not None else ""),
            f"rejected by the filter: {sum(self.rejected.values())}" + _counts(self.rejected),
            f"annotator errors: {sum(self.annotator_errors.values())}" + _counts(self.annotator_errors),
            f"summaries truncated to max_chars: {self.truncated}",
            f"on_reject={self.on_reject}: dropped {self.dropped}, given the placeholder {self.placeholder}",
        ]
        if self.cache_invalidated:
            lines.append(f"stale caches re-annotated: {', '.join(self.cache_invalidated)}")
        return "\n".join(lines)


def _counts(c: dict[str, int]) -> str:
    return " (" + ", ".join(f"{k} {v}" for k, v in sorted(c.items())) + ")" if c else ""


class CotIndex:
    """Per-frame CoT records of a set of clips, and the policy for the rejected ones."""

    def __init__(self, records: dict[tuple[str, int], CotRecord], report: CotReport, on_reject: str) -> None:
        self.records = records  # (resolved clip path, frame) -> record
        self.report = report
        self.on_reject = on_reject

    @staticmethod
    def key(clip: ClipLike, frame: int) -> tuple[str, int]:
        return str(_path(clip).resolve()), int(frame)

    def __len__(self) -> int:
        return len(self.records)

    def __contains__(self, item: tuple[ClipLike, int]) -> bool:
        return self.key(*item) in self.records

    def get(self, clip: ClipLike, frame: int) -> CotRecord:
        rec = self.records.get(self.key(clip, frame))
        if rec is None:
            raise KeyError(f"{clip} frame {frame}: not annotated (pass it to annotate_clips)")
        return rec

    def usable(self, clip: ClipLike, frame: int) -> bool:
        """Whether the frame goes into training under the `on_reject` policy."""
        return self.get(clip, frame).kept or self.on_reject == "placeholder"

    def target(self, clip: ClipLike, frame: int) -> str | None:
        """The sample's `cot`: the summary of a complex frame, None for the placeholder."""
        rec = self.get(clip, frame)
        if not rec.kept and self.on_reject == "drop":
            raise KeyError(f"{clip} frame {frame}: annotation {rec.reason} and on_reject=drop: the frame is not used")
        return rec.summary

    def as_source(self) -> CotTargets:
        """For `deepsight.data.SampleBuilder(cot=...)`: `.get(clip, frame)` is the target."""
        return CotTargets(self)

    def frames(self) -> list[tuple[Path, int]]:
        """The usable (clip, frame) pairs, in annotation order."""
        return [(Path(c), f) for (c, f), r in self.records.items() if r.kept or self.on_reject == "placeholder"]


class CotTargets:
    """The data module's view of an index: `get(clip, frame) -> str | None` (= `target`)."""

    def __init__(self, index: CotIndex) -> None:
        self.index = index

    def get(self, clip: ClipLike, frame: int) -> str | None:
        return self.index.target(clip, frame)


# --------------------------------------------------------------------------- clips


ClipLike = Path | str | Clip  # a clip folder, or deepsight.data's opened Clip


def _path(clip: ClipLike) -> Path:
    return Path(clip.path if isinstance(clip, Clip) else clip)


def clip_hz(clip: Clip) -> float:
    """Frame rate: meta.json's `hz` (embedded world), else Bench2Drive's 10 Hz."""
    hz = clip.meta.get("hz", 10)
    if not isinstance(hz, int | float) or isinstance(hz, bool) or hz <= 0:
        raise ClipError(f"{clip.path / 'meta.json'}: 'hz' must be a positive number, got {hz!r}")
    return float(hz)


def clip_fingerprint(clip: ClipLike) -> str:
    """Changes when the clip is re-collected, not when it is copied (no mtimes): copying the
    data must not pay for re-annotation. A source without a clip folder of its own (a
    nuScenes scene) gives its own fingerprint (its records in the shared tables)."""
    own = getattr(clip, "fingerprint", None)
    return own() if callable(own) else shared_clip_fingerprint(_path(clip), ("anno",), mtimes=False)


def _number(clip: Clip, frame: int, key: str) -> float:
    v = clip.anno(frame).get(key)
    if not isinstance(v, int | float) or isinstance(v, bool):
        raise ClipError(f"{clip.path}/anno/{frame:05d}.json.gz: '{key}' must be a number, got {v!r}")
    return float(v)


def frame_contexts(clip: Clip, frames: list[int], history_s: float = 2.0) -> list[FrameContext]:
    """Contexts for `frames` of a clip, each with the speed/yaw history of the last
    `history_s` seconds (fewer frames at the clip start)."""
    hz = clip_hz(clip)
    span = round(history_s * hz)
    out = []
    for f in frames:
        past = range(max(0, f - span), f + 1)
        speeds = [_number(clip, i, "speed") for i in past]
        thetas = [_number(clip, i, "theta") for i in past]
        out.append(FrameContext(clip.path, f, clip.anno(f), speeds, thetas, hz, image_file=clip.image_path))
    return out


# --------------------------------------------------------------------------- cache


def cache_key(annotator: Annotator) -> str:
    """`<name>-<hash of name, version and fingerprint>`: a new prompt or setting, a new cache."""
    ident = {"name": annotator.name, "version": annotator.version, "config": annotator.fingerprint()}
    digest = hashlib.sha256(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()[:12]
    return f"{annotator.name}-{digest}"


def _load_cache(path: Path, fingerprint: str) -> dict[int, str] | None:
    """Cached raw texts by frame; None when the cache is stale or unreadable."""
    if not path.is_file():
        return {}
    try:
        lines = path.read_text().splitlines()
        head = json.loads(lines[0])["_header"]
        if head.get("format") != CACHE_FORMAT or head.get("clip_fingerprint") != fingerprint:
            return None
        rows = [json.loads(line) for line in lines[1:]]
        return {int(r["frame"]): str(r["raw"]) for r in rows}
    except (OSError, ValueError, KeyError, IndexError, TypeError, AttributeError) as e:
        log.warning("%s: unreadable cache (%s); the clip is re-annotated", path, e)
        return None


def _write_cache(path: Path, header: dict[str, Any], raws: dict[int, str]) -> None:
    with atomic_path(path) as tmp, tmp.open("w") as f:
        f.write(json.dumps({"_header": header}) + "\n")
        for frame in sorted(raws):
            f.write(json.dumps({"frame": frame, "raw": raws[frame]}) + "\n")


# --------------------------------------------------------------------------- pipeline


def make_record(raw: str, max_chars: int, filter_cfg: FilterConfig | None = None, cached: bool = False) -> CotRecord:
    """Format filter, then classify: the record of one successfully annotated frame."""
    res = check_format(raw, filter_cfg or FilterConfig())
    if not res.ok or res.parsed is None:
        return CotRecord(raw, None, None, False, res.reason, res.detail, cached=cached)
    target = classify(res.parsed, max_chars)
    return CotRecord(raw, target.complex, target.cot, True, "ok", truncated=target.truncated, cached=cached)


def _group_frames(clips: list[Clip], frames: Iterable[tuple[ClipLike, int]] | None) -> list[tuple[Clip, list[int]]]:
    """Requested frames per clip: all of them, or those of `frames` (checked to exist)."""
    dup = [n for n, k in Counter(c.name for c in clips).items() if k > 1]
    if dup:
        raise ValueError(f"clips with the same folder name share a cache file: {dup}")
    if frames is None:
        return [(c, list(range(c.frames))) for c in clips]
    by_path = {c.path.resolve(): i for i, c in enumerate(clips)}
    wanted: list[set[int]] = [set() for _ in clips]
    for clip, frame in frames:
        i = by_path.get(_path(clip).resolve())
        if i is None:
            raise ValueError(f"frame ({clip}, {frame}): its clip is not in `clips`")
        if not 0 <= int(frame) < clips[i].frames:
            raise ClipError(f"{clips[i].path}/anno/{int(frame):05d}.json.gz: requested frame does not exist "
                            f"(the clip has {clips[i].frames} frames)")
        wanted[i].add(int(frame))
    return [(c, sorted(fs)) for c, fs in zip(clips, wanted, strict=True)]


def annotate_clips(
    clips: Sequence[ClipLike],
    annotator: Annotator,
    cache_dir: Path,
    frames: list[tuple[ClipLike, int]] | None = None,
    workers: int = 1,
    *,
    max_chars: int = 256,
    on_reject: str = "drop",
    filter_cfg: FilterConfig | None = None,
    history_s: float = 2.0,
    progress: bool = True,
    require: bool = False,
) -> CotIndex:
    """Annotate every frame of `clips` (or only `frames`), using and filling the cache
    (`require`: a frame not in it is a NotPreparedError instead).

    `workers` > 1 runs annotator calls in threads (for a chat server; the scene annotator
    is CPU-light). Annotator errors are per frame: counted, reported, not cached."""
    if on_reject not in ON_REJECT:
        raise ValueError(f"on_reject must be one of {ON_REJECT}, got {on_reject!r}")
    if max_chars < 1 or workers < 1:
        raise ValueError(f"max_chars and workers must be >= 1, got {max_chars} and {workers}")
    opened = [c if isinstance(c, Clip) else open_clip(Path(c)) for c in clips]
    wanted = _group_frames(opened, frames)
    key = cache_key(annotator)
    report = CotReport(frames=sum(len(f) for _, f in wanted), on_reject=on_reject)
    records: dict[tuple[str, int], CotRecord] = {}
    bar = tqdm(total=report.frames, desc=f"cot {annotator.name}", unit="frame", disable=not progress)
    pool = ThreadPoolExecutor(max_workers=workers) if workers > 1 else None

    def run(ctx: FrameContext) -> str | AnnotatorError:
        try:
            return annotator.annotate(ctx)
        except AnnotatorError as e:
            return e

    try:
        for clip, want in wanted:
            if not want:
                continue
            fp = clip_fingerprint(clip)
            path = Path(cache_dir) / key / f"{clip.name}.jsonl"
            cache = _load_cache(path, fp)
            if cache is None:
                report.cache_invalidated.append(clip.name)
                cache = {}
            todo = [f for f in want if f not in cache]
            if todo and require:
                raise NotPreparedError(f"CoT annotations ({annotator.name}): {clip.path}: {len(todo)} frames "
                                       f"(first {todo[0]}) not cached in {path}")
            hits = len(want) - len(todo)
            report.cached += hits
            bar.update(hits)
            new: dict[int, str | AnnotatorError] = {}
            contexts = frame_contexts(clip, todo, history_s)
            results = pool.map(run, contexts) if pool else map(run, contexts)
            for ctx, out in zip(contexts, results, strict=True):
                new[ctx.frame] = out
                bar.update(1)
            fresh = {f: r for f, r in new.items() if isinstance(r, str)}
            if fresh:
                _write_cache(path, {"format": CACHE_FORMAT, "annotator": annotator.name,
                                    "version": annotator.version, "config": annotator.fingerprint(),
                                    "clip": clip.name, "clip_fingerprint": fp}, {**cache, **fresh})
            report.annotated += len(fresh)
            for f in want:
                out = cache.get(f, new.get(f))
                if isinstance(out, AnnotatorError):
                    rec = CotRecord(None, None, None, False, f"error:{out.code}", str(out))
                else:
                    rec = make_record(out, max_chars, filter_cfg, cached=f in cache)
                records[CotIndex.key(clip.path, f)] = rec
    finally:
        bar.close()
        if pool:
            pool.shutdown()
    _tally(report, records)
    return CotIndex(records, report, on_reject)


def _tally(report: CotReport, records: Mapping[tuple[str, int], CotRecord]) -> None:
    rejected: Counter[str] = Counter()
    errors: Counter[str] = Counter()
    for (clip, frame), r in records.items():
        if r.kept:
            report.kept_complex += bool(r.complex)
            report.kept_simple += not r.complex
            report.truncated += r.truncated
            continue
        if r.reason.startswith("error:"):
            errors[r.reason.removeprefix("error:")] += 1
        else:
            rejected[r.reason] += 1
        report.failures.append({"clip": clip, "frame": frame, "reason": r.reason, "detail": r.detail})
    report.rejected, report.annotator_errors = dict(rejected), dict(errors)
    bad = len(report.failures)
    report.dropped, report.placeholder = (bad, 0) if report.on_reject == "drop" else (0, bad)


# --------------------------------------------------------------------------- config


@dataclass(frozen=True)
class CotConfig:
    """The `cot` config group (conf/cot/*.yaml) as a record, and its structured config:
    each cot file starts from `cot_schema` (Hydra's ConfigStore), so the YAML holds only
    what it sets and `cot.max_chars=abc` fails when the config is composed. `from_dict`
    builds it from a plain mapping (unknown keys named)."""

    enabled: bool = True  # false: samples carry no `cot`, the model gets no CoT tokens or loss
    annotator: str = "scene"  # scene: the embedded world's privileged scene_labels | chat: a VLM server
    chat: ChatConfig = ChatConfig()  # an OpenAI-compatible server (the paper used Qwen3-VL-235B)
    filter: FilterConfig = FilterConfig()
    max_chars: int = 256  # cap on a complex summary (the CoT target), cut at a sentence boundary
    on_reject: str = "drop"  # drop | placeholder: what training does with rejected or failed frames
    cache_dir: str = "data/cache/cot"
    workers: int = 1  # parallel annotator calls (threads); raise it for a chat server
    history_s: float = 2.0  # ego speed/yaw history the scene annotator reads the action from

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CotConfig:
        cfg = from_dict(cls, d, "cot")  # nested chat / filter records, unknown keys named
        if cfg.annotator not in ANNOTATORS:
            raise ValueError(f"cot.annotator must be one of {sorted(ANNOTATORS)}, got {cfg.annotator!r}")
        if cfg.on_reject not in ON_REJECT:
            raise ValueError(f"cot.on_reject must be one of {ON_REJECT}, got {cfg.on_reject!r}")
        return cfg


ANNOTATORS = {"scene": lambda cfg: SceneLabelAnnotator(), "chat": lambda cfg: ChatAnnotator(cfg.chat)}
ConfigStore.instance().store(group="cot", name="cot_schema", node=schema_node(CotConfig))


def make_annotator(cfg: CotConfig) -> Annotator:
    return ANNOTATORS[cfg.annotator](cfg)


def build_cot_index(
    cfg: CotConfig | Mapping[str, Any],
    clips: Sequence[ClipLike],
    frames: list[tuple[ClipLike, int]] | None = None,
    progress: bool = True,
    require: bool = False,
) -> CotIndex | None:
    """The data module's entry: None when CoT is off (`conf/cot/off.yaml`), else the index."""
    cfg = cfg if isinstance(cfg, CotConfig) else CotConfig.from_dict(cfg)
    if not cfg.enabled:
        return None
    return annotate_clips(
        clips, make_annotator(cfg), Path(cfg.cache_dir), frames, cfg.workers, max_chars=cfg.max_chars,
        on_reject=cfg.on_reject, filter_cfg=cfg.filter, history_s=cfg.history_s, progress=progress,
        require=require,
    )
