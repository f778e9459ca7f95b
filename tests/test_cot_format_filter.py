"""Format filter (every reason code) and classify (placeholder, summary, length cap)."""

from __future__ import annotations

import pytest

from deepsight.cot.format_filter import (
    REASONS,
    FilterConfig,
    ParsedCot,
    check_format,
    classify,
    truncate,
)

SIMPLE = "Action: cruising at a steady 8.2 m/s.\nComplexity: simple\nSummary: Keep the lane and hold the current speed."
COMPLEX = (
    "Action: decelerating from 9.0 to 6.5 m/s over the last 2.0 s.\n"
    "Complexity: complex - a siren vehicle approaches from behind; social convention requires making room.\n"
    "Summary: An emergency vehicle is approaching from behind,   move aside\nand let it pass."
)


def test_accepts_a_simple_and_a_complex_annotation() -> None:
    s = check_format(SIMPLE)
    assert s.ok and s.reason == "ok" and s.parsed is not None
    assert s.parsed == ParsedCot("cruising at a steady 8.2 m/s.", "simple",
                                 "Keep the lane and hold the current speed.", False)
    c = check_format(COMPLEX)
    assert c.ok and c.parsed is not None and c.parsed.complex
    assert c.parsed.action.startswith("decelerating from 9.0")
    assert c.parsed.summary.startswith("An emergency vehicle")


@pytest.mark.parametrize("raw", [
    "1. **Action:** accelerating from 2.0 to 4.0 m/s\n2. **Complexity:** Simple.\n3. **Summary:** Speed up smoothly.",
    "<think>the road is empty</think>\n(1) ACTION: stopped\n(2) complexity: simple\n(3) summary: Stop and hold position.",
    "- Action: cruising\n- Complexity: simple\n- Summary: Follow the lane.",
    "Action: cruising\nComplexity: The scene is simple.\nSummary: Follow the lane.",
    "Action: braking\nComplexity: This scene is complex because a fire truck is behind\n"
    "Summary: A fire truck is approaching; let it pass.",
    "Action: braking\nComplexity: Complex \u2013 simple lane following ignores the siren.\n"
    "Summary: A fire truck is approaching; let it pass.",
    "Action: stopped at the line Complexity: complex - a stop sign requires a full stop. "
    "Summary: A stop sign governs the junction; stop fully, then go.",
])
def test_accepts_numbering_markdown_and_a_thinking_block(raw: str) -> None:
    r = check_format(raw)
    assert r.ok, (r.reason, r.detail)
    assert r.parsed is not None and "*" not in r.parsed.summary and r.parsed.summary[0].isupper()


BAD = {
    "empty": ["", "   \n "],
    "preamble": ["Sure! Here is the analysis.\n" + SIMPLE],
    "missing_part": [
        "Complexity: simple\nSummary: Keep the lane.",
        "Action: cruising\nSummary: Keep the lane.",
        "Action: cruising\nComplexity: simple",
        "The ego is cruising; keep the lane.",
    ],
    "duplicate_part": [SIMPLE + "\nSummary: Keep the lane."],
    "out_of_order": ["Complexity: simple\nAction: cruising\nSummary: Keep the lane."],
    "empty_part": ["Action: cruising\nComplexity: simple\nSummary:   ", "Action:\nComplexity: simple\nSummary: Go."],
    "unknown_action": ["Action: the sky is blue\nComplexity: simple\nSummary: Keep the lane."],
    "bad_complexity": ["Action: cruising\nComplexity: medium\nSummary: Keep the lane.",
                       "Action: cruising\nComplexity: not simple\nSummary: Keep the lane.",
                       "Action: cruising\nComplexity: non-complex\nSummary: Keep the lane."],
    "simple_with_reasoning": [
        "Action: cruising\nComplexity: simple - nothing special on the road\nSummary: Keep the lane.",
        "Action: cruising\nComplexity: The scene is simple because nothing happens\nSummary: Keep the lane.",
        "Action: cruising\nComplexity: simple\nSummary: Keep the lane because the road is clear.",
        "Action: cruising\nComplexity: simple\nSummary: Keep the lane. The road ahead is clear.",
        "Action: cruising\nComplexity: simple\nSummary: " + " ".join(["keep"] * 17),
    ],
    "complex_without_justification": [
        "Action: cruising\nComplexity: complex\nSummary: A pedestrian is crossing ahead; stop and wait.",
        "Action: cruising\nComplexity: **Complex.**\nSummary: A pedestrian is crossing ahead; stop and wait.",
        "Action: cruising\nComplexity: it is complex\nSummary: A pedestrian is crossing ahead; stop and wait.",
    ],
    "complex_without_reasoning": [
        "Action: cruising\nComplexity: complex - a red light ahead\nSummary: None.",
        "Action: cruising\nComplexity: complex - a red light ahead\nSummary: n/a",
        "Action: cruising\nComplexity: complex - a red light ahead\nSummary: Stop now.",
    ],
}


@pytest.mark.parametrize(("reason", "raw"), [(r, raw) for r, raws in BAD.items() for raw in raws])
def test_rejects_with_its_reason_code(reason: str, raw: str) -> None:
    r = check_format(raw)
    assert not r.ok and r.parsed is None
    assert r.reason == reason, (r.reason, r.detail)
    assert r.detail  # a human-readable why


def test_every_reason_code_is_exercised() -> None:
    assert set(BAD) == set(REASONS)


def test_thresholds_come_from_the_config() -> None:
    raw = "Action: cruising\nComplexity: simple\nSummary: Keep the lane and hold the current speed."
    assert check_format(raw).ok
    assert check_format(raw, FilterConfig(simple_max_words=5)).reason == "simple_with_reasoning"
    short = "Action: cruising\nComplexity: complex - a red light\nSummary: Stop at the line."
    assert check_format(short).reason == "complex_without_reasoning"
    assert check_format(short, FilterConfig(complex_min_words=3)).ok


def test_classify_simple_is_the_placeholder_and_complex_the_summary() -> None:
    simple = check_format(SIMPLE).parsed
    assert simple is not None
    t = classify(simple, max_chars=256)
    assert (t.complex, t.cot, t.truncated) == (False, None, False)
    complex_ = check_format(COMPLEX).parsed
    assert complex_ is not None
    t = classify(complex_, max_chars=256)
    assert t.complex and not t.truncated
    assert t.cot == "An emergency vehicle is approaching from behind, move aside and let it pass."


def test_truncation_cuts_at_a_sentence_boundary() -> None:
    text = "The light is red. Stop at the line. Wait for green before going on."
    assert truncate(text, 100) == (text, False)
    assert truncate(text, 40) == ("The light is red. Stop at the line.", True)
    assert truncate(text, 35) == ("The light is red. Stop at the line.", True)
    assert truncate(text, 34) == ("The light is red.", True)
    # not even one sentence fits: cut at a word boundary and close the sentence
    assert truncate("A very long first sentence with many words", 20) == ("A very long first.", True)
    parsed = ParsedCot("cruising", "complex - red light", text, True)
    t = classify(parsed, max_chars=40)
    assert t.truncated and t.cot == "The light is red. Stop at the line." and len(t.cot) <= 40
