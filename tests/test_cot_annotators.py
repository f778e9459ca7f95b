"""Scene-label annotator: every cue and action passes the filter, complex exactly with a
long-tail cue, the action part read from the ego history; and the motion classifier."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from deepsight.conventions import CUES, EXPERT_ACTIONS, LONG_TAIL_CUES
from deepsight.cot.annotators import (
    MissingSceneLabelsError,
    SceneLabelAnnotator,
    describe_motion,
)
from deepsight.cot.format_filter import check_format, classify
from deepsight.cot.pipeline import frame_contexts
from deepsight.data.clips import open_clip
from tests.test_cot_clips import write_clip

# The brief's long-tail list: emergency vehicle, construction zone, stop sign, red light,
# walker crossing, blocked lane / parked obstacle, cut-in, hard-braking lead.
EXPECTED_LONG_TAIL = {"emergency_vehicle", "construction_zone", "stop_sign", "red_light", "walker_crossing",
                      "blocked_lane", "parked_obstacle", "cut_in", "lead_vehicle_braking"}
DOC_CUES = {"emergency_vehicle", "construction_zone", "parked_obstacle", "blocked_lane", "oncoming_traffic",
            "stop_sign", "red_light", "yellow_light", "green_light", "walker_crossing", "lead_vehicle_braking",
            "cut_in", "merging_traffic", "junction"}


def _raw(tmp_path: Path, cues: list[str], action: str = "follow_lane", speeds: list[float] | None = None,
         details: dict | None = None, name: str = "YieldToEmergencyVehicle_Embedded_Route1_Weather0") -> str:
    speeds = speeds or [6.0] * 25
    n = len(speeds)
    clip = write_clip(tmp_path, name, speeds=speeds, cues=[cues] * n, actions=[action] * n,
                      details=[details or {}] * n)
    (ctx,) = frame_contexts(open_clip(clip), [n - 1])
    return SceneLabelAnnotator().annotate(ctx)


def _part(raw: str, name: str) -> str:
    m = re.search(rf"^{name}: (.*)$", raw, re.M)
    assert m, raw
    return m.group(1)


def test_cue_vocabulary_matches_the_data_format_doc() -> None:
    assert set(CUES) == DOC_CUES and len(CUES) == len(DOC_CUES)
    assert set(LONG_TAIL_CUES) == EXPECTED_LONG_TAIL


@pytest.mark.parametrize("cue", sorted(DOC_CUES) + ["(none)"])
def test_each_cue_passes_the_filter_and_is_complex_exactly_when_long_tail(tmp_path: Path, cue: str) -> None:
    raw = _raw(tmp_path, [] if cue == "(none)" else [cue])
    res = check_format(raw)
    assert res.ok, (res.reason, res.detail, raw)
    assert res.parsed is not None and res.parsed.complex == (cue in EXPECTED_LONG_TAIL)
    target = classify(res.parsed, max_chars=256)
    if cue in EXPECTED_LONG_TAIL:
        assert target.cot and len(target.cot.split()) >= 5 and not target.truncated
    else:
        assert target.cot is None


@pytest.mark.parametrize("action", EXPERT_ACTIONS)
def test_every_expert_action_passes_simple_and_complex(tmp_path: Path, action: str) -> None:
    for i, cues in enumerate([[], ["junction", "green_light"], ["cut_in", "oncoming_traffic"],
                              ["parked_obstacle", "oncoming_traffic", "construction_zone"]]):
        raw = _raw(tmp_path / str(i), cues, action)
        res = check_format(raw)
        assert res.ok, (res.reason, res.detail, raw)
        assert res.parsed is not None and res.parsed.complex == bool(set(cues) & EXPECTED_LONG_TAIL)


def test_emergency_vehicle_from_behind_reads_like_the_paper(tmp_path: Path) -> None:
    raw = _raw(tmp_path, ["emergency_vehicle"], "yield_emergency", details={"emergency_vehicle": {"position": "behind"}})
    assert _part(raw, "Complexity").startswith("complex - ")
    summary = _part(raw, "Summary").lower()
    assert "behind" in summary and ("emergency vehicle" in summary or "siren" in summary)
    assert "let it pass" in summary or "let it go by" in summary


def test_distance_detail_is_used_when_given(tmp_path: Path) -> None:
    raw = _raw(tmp_path, ["construction_zone"], "overtake_left", details={"construction_zone": {"distance": 31.6}})
    assert "about 32 m ahead" in raw


def test_text_is_deterministic_per_clip_and_frame_and_varied_across_frames(tmp_path: Path) -> None:
    n = 40
    kw = dict(speeds=[6.0] * n, cues=[["red_light"]] * n, actions=["stop"] * n)
    a = write_clip(tmp_path / "a", "SignalizedJunctionLeftTurn_Embedded_Route7_Weather1", **kw)
    b = write_clip(tmp_path / "b", "SignalizedJunctionLeftTurn_Embedded_Route7_Weather1", **kw)
    ann = SceneLabelAnnotator()
    texts_a = [ann.annotate(c) for c in frame_contexts(open_clip(a), list(range(n)))]
    texts_b = [ann.annotate(c) for c in frame_contexts(open_clip(b), list(range(n)))]
    assert texts_a == texts_b  # same clip name and frame: same words, wherever the clip lies
    assert len({_part(t, "Summary") for t in texts_a}) >= 4  # varied wording


SPEED_UP = [2.0 + 0.25 * i for i in range(21)]  # +2.5 m/s^2
SLOW_DOWN = [10.0 - 0.2 * i for i in range(21)]  # -2.0 m/s^2


@pytest.mark.parametrize(("speeds", "pattern", "numbers"), [
    (SPEED_UP, r"accelerat|speeding up", ("2.0", "7.0")),
    (SLOW_DOWN, r"decelerat|slowing down", ("10.0", "6.0")),
    ([7.0] * 21, r"cruising|constant speed", ("7.0",)),
])
def test_action_follows_the_speed_history_not_the_labels(tmp_path: Path, speeds: list[float], pattern: str,
                                                         numbers: tuple[str, ...]) -> None:
    actions = []
    for i, expert in enumerate(["accelerate", "stop", "follow_lane"]):
        raw = _raw(tmp_path / str(i), ["red_light"], expert, speeds=speeds)
        actions.append(_part(raw, "Action"))
    assert re.search(pattern, actions[0]), actions[0]
    assert all(x in actions[0] for x in numbers), actions[0]
    assert len(set(actions)) == 1  # the expert's decision does not leak into the action part


def test_missing_scene_labels_names_the_clip_and_the_chat_annotator(tmp_path: Path) -> None:
    clip = write_clip(tmp_path, "Accident_Town03_Route101_Weather23", scene_labels=False)
    (ctx,) = frame_contexts(open_clip(clip), [3])
    with pytest.raises(MissingSceneLabelsError, match=r"Accident_Town03_Route101_Weather23.*chat"):
        SceneLabelAnnotator().annotate(ctx)


def test_unknown_cue_or_action_names_the_file(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"00024\.json\.gz.*'flying_saucer'"):
        _raw(tmp_path / "a", ["flying_saucer"])
    with pytest.raises(ValueError, match=r"00024\.json\.gz.*'moonwalk'"):
        _raw(tmp_path / "b", [], "moonwalk")


def _m(speeds: list[float], thetas: list[float] | None = None):
    return describe_motion(speeds, thetas or [0.0] * len(speeds), hz=10.0)


def test_motion_labels() -> None:
    up = _m(SPEED_UP)
    assert up.label == "accelerating" and up.accel == pytest.approx(2.5) and up.span_s == pytest.approx(2.0)
    assert (up.v_then, up.v_now) == (2.0, 7.0)
    assert _m(SLOW_DOWN).label == "decelerating" and _m(SLOW_DOWN).accel == pytest.approx(-2.0)
    assert _m([12.0 - 0.5 * i for i in range(21)]).label == "braking_hard"
    assert _m([7.0 + 0.01 * (-1) ** i for i in range(21)]).label == "cruising"
    assert _m([0.0] * 21).label == "stopped"
    assert _m([3.0 - 0.15 * i for i in range(21)]).label == "stopping"
    assert _m([0.0] * 10 + [0.5 * i for i in range(1, 12)]).label == "starting"
    assert _m([6.0]).label == "moving" and _m([0.1]).label == "stopped"


def test_turn_direction_follows_carla_yaw() -> None:
    yaw_right = [math.radians(2.0 * i) for i in range(21)]  # +40 deg: toward +y, the right
    assert _m([6.0] * 21, yaw_right).turn == "right"
    assert _m([6.0] * 21, [-y for y in yaw_right]).turn == "left"
    # crossing the +-pi seam is a small turn, not a full circle
    seam = [math.pi - 0.01 + 0.001 * i for i in range(21)]
    assert _m([6.0] * 21, [(t + math.pi) % (2 * math.pi) - math.pi for t in seam]).turn == ""
    assert _m([0.5] * 21, yaw_right).turn == ""  # creeping: heading noise is no turn
