"""Pipeline: records and report, cache hits and invalidation, the on_reject policy,
truncation counts, annotator errors, configs and the CLI."""

from __future__ import annotations

import dataclasses
import json
import shutil
import threading
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from deepsight.cot.__main__ import main
from deepsight.cot.annotators import AnnotatorError, FrameContext, SceneLabelAnnotator
from deepsight.cot.pipeline import CotConfig, annotate_clips, build_cot_index, cache_key
from deepsight.data.clips import ClipError, open_clip
from tests.test_cot_clips import write_clip

CONF = Path(__file__).resolve().parents[1] / "conf"


class Counting:
    """Wraps an annotator and counts its calls (thread-safe, for workers > 1)."""

    def __init__(self, inner, version: str | None = None) -> None:
        self.inner, self.calls, self.lock = inner, 0, threading.Lock()
        self.name, self.version = inner.name, version or inner.version

    def fingerprint(self) -> dict:
        return self.inner.fingerprint()

    def annotate(self, frame: FrameContext) -> str:
        with self.lock:
            self.calls += 1
        return self.inner.annotate(frame)


class Scripted:
    """Answers from a function of the frame: text, or an AnnotatorError to raise."""

    name, version = "scripted", "v1"

    def __init__(self, fn) -> None:
        self.fn, self.calls = fn, 0

    def fingerprint(self) -> dict:
        return {}

    def annotate(self, frame: FrameContext) -> str:
        self.calls += 1
        out = self.fn(frame.frame)
        if isinstance(out, AnnotatorError):
            raise out
        return out


GOOD_SIMPLE = "Action: cruising\nComplexity: simple\nSummary: Keep the lane."
GOOD_COMPLEX = "Action: cruising\nComplexity: complex - a red light\nSummary: The light ahead is red; stop at the line."
MALFORMED = "Action: cruising\nSummary: Keep the lane."


def _clips(tmp_path: Path) -> list[Path]:
    """Two clips, 10 + 6 frames; 4 + 2 frames carry long-tail cues."""
    a = write_clip(tmp_path / "clips", "YieldToEmergencyVehicle_Embedded_Route1_Weather0", speeds=[8.0] * 10,
                   cues=[["emergency_vehicle"]] * 4 + [["junction"]] * 2 + [[]] * 4,
                   actions=["yield_emergency"] * 4 + ["follow_lane"] * 6)
    b = write_clip(tmp_path / "clips", "VanillaSignalizedTurnEncounterRedLight_Embedded_Route2_Weather1",
                   speeds=[6.0 - i for i in range(6)], cues=[["red_light", "junction"]] * 2 + [["green_light"]] * 4,
                   actions=["stop"] * 2 + ["accelerate"] * 4)
    return [a, b]


def test_records_targets_and_report(tmp_path: Path) -> None:
    clips = _clips(tmp_path)
    index = annotate_clips(clips, SceneLabelAnnotator(), tmp_path / "cache", progress=False)
    r = index.report
    assert (r.frames, r.annotated, r.cached) == (16, 16, 0)
    assert (r.kept_complex, r.kept_simple) == (6, 10)
    assert r.complex_fraction == pytest.approx(6 / 16)
    assert r.rejected == {} and r.annotator_errors == {} and r.dropped == 0
    rec = index.get(clips[0], 2)
    assert rec.kept and rec.complex and rec.reason == "ok" and "Action:" in rec.raw
    assert index.target(clips[0], 2) == rec.summary
    assert "emergency" in rec.summary.lower() or "siren" in rec.summary.lower()
    assert index.target(clips[0], 7) is None and index.get(clips[0], 7).complex is False
    assert index.target(str(clips[1]), 0)  # str paths work too
    assert len(index.frames()) == 16 and len(index) == 16
    with pytest.raises(KeyError, match="not annotated"):
        index.get(clips[0], 99)
    assert "complex fraction 37.5%" in r.format()


def test_data_module_view_takes_opened_clips(tmp_path: Path) -> None:
    """deepsight.data passes its `Clip` objects: `as_source().get` is the sample's `cot`,
    `usable` is the datamodule's `keep` filter."""
    clips = [open_clip(p) for p in _clips(tmp_path)]
    texts = {i: GOOD_SIMPLE if i % 3 else GOOD_COMPLEX for i in range(10)} | {4: MALFORMED}
    idx = annotate_clips(clips[:1], Scripted(texts.__getitem__), tmp_path / "cache", progress=False)
    source, clip = idx.as_source(), clips[0]
    assert source.get(clip, 0) == "The light ahead is red; stop at the line."
    assert source.get(clip, 1) is None
    assert source.get(str(clip.path), 3) == source.get(clip.path, 3) == source.get(clip, 3)
    assert [f for f in range(10) if not idx.usable(clip, f)] == [4]


def test_second_run_is_served_from_the_cache(tmp_path: Path) -> None:
    clips = _clips(tmp_path)
    first = Counting(SceneLabelAnnotator())
    a = annotate_clips(clips, first, tmp_path / "cache", progress=False)
    assert first.calls == 16
    again = Counting(SceneLabelAnnotator())
    b = annotate_clips(clips, again, tmp_path / "cache", progress=False)
    assert again.calls == 0 and b.report.cached == 16 and b.report.annotated == 0
    assert b.records == {k: dataclasses.replace(v, cached=True) for k, v in a.records.items()}
    # JSONL per clip: a header line, then one line per frame; no temporary files left
    folder = tmp_path / "cache" / cache_key(first)
    files = sorted(p.name for p in folder.iterdir())
    assert files == sorted(f"{c.name}.jsonl" for c in clips)
    lines = (folder / f"{clips[0].name}.jsonl").read_text().splitlines()
    assert json.loads(lines[0])["_header"]["clip"] == clips[0].name
    assert [json.loads(x)["frame"] for x in lines[1:]] == list(range(10))
    # a new template version is a new cache
    bumped = Counting(SceneLabelAnnotator(), version="scene-v999")
    annotate_clips(clips, bumped, tmp_path / "cache", progress=False)
    assert bumped.calls == 16 and cache_key(bumped) != cache_key(first)


def test_frame_subsets_fill_the_cache_incrementally(tmp_path: Path) -> None:
    clips = _clips(tmp_path)
    ann = Counting(SceneLabelAnnotator())
    part = annotate_clips(clips, ann, tmp_path / "cache", frames=[(clips[0], 1), (clips[0], 3), (clips[1], 5)],
                          progress=False)
    assert ann.calls == 3 and len(part) == 3 and (clips[0], 3) in part and (clips[0], 2) not in part
    full = annotate_clips(clips, ann, tmp_path / "cache", progress=False)
    assert ann.calls == 16 and full.report.cached == 3 and full.report.annotated == 13
    with pytest.raises(ClipError, match="00042.json.gz"):
        annotate_clips(clips, ann, tmp_path / "cache", frames=[(clips[0], 42)], progress=False)


def test_a_recollected_clip_is_reannotated(tmp_path: Path) -> None:
    clips = _clips(tmp_path)
    annotate_clips(clips, SceneLabelAnnotator(), tmp_path / "cache", progress=False)
    shutil.rmtree(clips[1])
    write_clip(tmp_path / "clips", clips[1].name, speeds=[3.0] * 7)
    ann = Counting(SceneLabelAnnotator())
    idx = annotate_clips(clips, ann, tmp_path / "cache", progress=False)
    assert ann.calls == 7 and idx.report.cache_invalidated == [clips[1].name]
    assert idx.report.cached == 10


@pytest.mark.parametrize("policy", ["drop", "placeholder"])
def test_on_reject_policy(tmp_path: Path, policy: str) -> None:
    (clip,) = _clips(tmp_path)[:1]
    texts = {0: GOOD_COMPLEX, 1: MALFORMED, 2: GOOD_SIMPLE}
    ann = Scripted(lambda f: texts.get(f, AnnotatorError("http_503", f"frame {f}: HTTP 503")))
    idx = annotate_clips([clip], ann, tmp_path / "cache", on_reject=policy, progress=False)
    r = idx.report
    assert r.rejected == {"missing_part": 1} and r.annotator_errors == {"http_503": 7}
    assert (r.kept_complex, r.kept_simple) == (1, 1)
    assert (r.dropped, r.placeholder) == ((8, 0) if policy == "drop" else (0, 8))
    assert len(r.failures) == 8 and r.failures[0] == {
        "clip": str(clip.resolve()), "frame": 1, "reason": "missing_part", "detail": "missing complexity"}
    assert idx.get(clip, 1).reason == "missing_part" and idx.get(clip, 5).reason == "error:http_503"
    assert idx.target(clip, 0) == "The light ahead is red; stop at the line."
    if policy == "drop":
        with pytest.raises(KeyError, match="on_reject=drop"):
            idx.target(clip, 1)
        assert [f for _, f in idx.frames()] == [0, 2]
    else:
        assert idx.target(clip, 1) is None and idx.target(clip, 5) is None
        assert len(idx.frames()) == 10


def test_failed_frames_are_not_cached_and_retried(tmp_path: Path) -> None:
    (clip,) = _clips(tmp_path)[:1]
    flaky = Scripted(lambda f: AnnotatorError("timeout", "slow") if f % 2 else GOOD_SIMPLE)
    annotate_clips([clip], flaky, tmp_path / "cache", progress=False)
    healed = Scripted(lambda f: GOOD_SIMPLE)
    idx = annotate_clips([clip], healed, tmp_path / "cache", progress=False)
    assert healed.calls == 5 and idx.report.cached == 5 and idx.report.annotator_errors == {}


def test_long_summaries_are_truncated_and_counted(tmp_path: Path) -> None:
    clips = _clips(tmp_path)
    idx = annotate_clips(clips, SceneLabelAnnotator(), tmp_path / "cache", max_chars=40, progress=False)
    complex_ = [r for r in idx.records.values() if r.complex]
    assert idx.report.truncated == sum(r.truncated for r in complex_) > 0
    assert all(len(r.summary) <= 40 and r.summary.endswith(".") for r in complex_)


def test_workers_give_the_same_records(tmp_path: Path) -> None:
    clips = _clips(tmp_path)
    one = annotate_clips(clips, SceneLabelAnnotator(), tmp_path / "c1", progress=False)
    two = annotate_clips(clips, SceneLabelAnnotator(), tmp_path / "c2", workers=3, progress=False)
    assert one.records == two.records


def test_bad_arguments_are_named(tmp_path: Path) -> None:
    clips = _clips(tmp_path)
    with pytest.raises(ValueError, match="on_reject"):
        annotate_clips(clips, SceneLabelAnnotator(), tmp_path / "c", on_reject="keep")
    with pytest.raises(ValueError, match="same folder name"):
        annotate_clips([clips[0], clips[0]], SceneLabelAnnotator(), tmp_path / "c")
    with pytest.raises(ClipError, match="no anno"):
        annotate_clips([tmp_path], SceneLabelAnnotator(), tmp_path / "c")


@pytest.fixture
def compose_cot():
    def _compose(name: str, *overrides: str):
        GlobalHydra.instance().clear()
        try:
            with initialize_config_dir(str(CONF), version_base="1.3"):
                return compose(overrides=["+paths=default", f"+cot={name}", *overrides])
        finally:
            GlobalHydra.instance().clear()
    return _compose


def test_configs_compose(compose_cot, tmp_path: Path) -> None:
    cfg = CotConfig.from_dict(compose_cot("adaptive", f"paths.root={tmp_path}").cot)
    assert cfg.enabled and cfg.annotator == "scene" and cfg.on_reject == "drop"
    assert cfg.cache_dir == f"{tmp_path}/data/cache/cot"
    assert cfg.chat.api_key_env == "DEEPSIGHT_COT_API_KEY" and cfg.chat.history_offsets == (20, 10, 5)
    assert cfg.max_chars == 256 and cfg.filter.simple_max_words == 16
    off = compose_cot("off").cot
    assert build_cot_index(off, []) is None
    with pytest.raises(ValueError, match=r"cot.chat: unknown key\(s\) \['modle'\]"):
        CotConfig.from_dict({"chat": {"modle": "x"}})
    with pytest.raises(ValueError, match="cot.annotator"):
        CotConfig.from_dict({"annotator": "oracle"})


def test_build_cot_index_from_config(compose_cot, tmp_path: Path) -> None:
    clips = _clips(tmp_path)
    cfg = compose_cot("adaptive", f"paths.root={tmp_path}", "cot.on_reject=placeholder").cot
    idx = build_cot_index(cfg, clips, progress=False)
    assert idx is not None and idx.on_reject == "placeholder" and idx.report.kept_complex == 6
    assert (tmp_path / "data" / "cache" / "cot").is_dir()


def test_cli(tmp_path: Path, capsys) -> None:
    _clips(tmp_path)
    out = tmp_path / "report.json"
    rc = main([str(tmp_path / "clips"), "--quiet", "--out", str(out), f"paths.root={tmp_path}"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "2 clips" in printed and "kept simple 10, kept complex 6" in printed
    data = json.loads(out.read_text())
    assert data["report"]["complex_fraction"] == pytest.approx(0.375) and len(data["clips"]) == 2
    assert main([str(tmp_path / "clips"), "--quiet", "--stride", "2", f"paths.root={tmp_path}"]) == 0
    assert "frames 8: annotated 0, from cache 8" in capsys.readouterr().out


def test_cli_on_real_bench2drive_clip_says_use_chat(tmp_path: Path, capsys) -> None:
    write_clip(tmp_path / "b2d", "Accident_Town03_Route101_Weather23", scene_labels=False)
    rc = main([str(tmp_path / "b2d"), "--quiet", f"paths.root={tmp_path}"])
    err = capsys.readouterr().err
    assert rc == 2 and "Accident_Town03_Route101_Weather23" in err and "--annotator chat" in err


def test_a_corrupt_cache_is_reannotated_and_said_so(tmp_path: Path, caplog) -> None:
    clips = _clips(tmp_path)
    ann = SceneLabelAnnotator()
    annotate_clips(clips, ann, tmp_path / "cache", progress=False)
    (tmp_path / "cache" / cache_key(ann) / f"{clips[0].name}.jsonl").write_text("[1, 2]\n{not json")
    idx = annotate_clips(clips, ann, tmp_path / "cache", progress=False)
    assert idx.report.cache_invalidated == [clips[0].name] and idx.report.annotated == 10
    assert "unreadable cache" in caplog.text
