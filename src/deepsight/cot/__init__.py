"""Adaptive chain-of-thought annotation (paper Sec. 3.3 and App. A "Reasoning Annotation Pipeline").

Per frame, an annotator writes a raw reasoning in three parts, in this order:

    Action: <the ego's current motion, inferred from its history only: accelerating,
            cruising, decelerating, stopped, starting, braking hard, turning left/right ...>
    Complexity: simple
            or: complex - <why the decision needs external knowledge: rules, social
                convention, another road user's intent>
    Summary: <simple: a short decision with no explanation, e.g. "Keep the lane and hold
             the current speed."; complex: the key reasoning and the decision, e.g. "An
             emergency vehicle is approaching from behind; move aside and let it pass.">

These are the three things the paper's prompt to Qwen3-VL-235B asks for: (1) infer the
current action from history, (2) decide whether complex decision-making is required,
(3) summarise. Headers are case-insensitive and may carry list numbers or markdown bold;
nothing but a `<think>...</think>` block may come before the Action part. As in the paper,
the label is the word "simple" or "complex" in the Complexity part (the first one, not
negated); filler before it ("The scene is") is allowed, any other text counts as reasoning.

Then two rule-based stages (`format_filter`): the **format filter** rejects a malformed
annotation with a reason code (parts missing, out of order, judged simple but still
reasoning, judged complex without reasoning, ...), and **classify** makes the training
target: simple -> None (the model's CoT placeholder token), complex -> the summary only,
whitespace-normalised and capped at `max_chars` at a sentence boundary.

`pipeline.annotate_clips` runs an annotator over clips with an on-disk cache and returns
a `CotIndex` (per-frame `CotRecord`s, the sample's `cot` via `target()`) and a
`CotReport`. CLI: `python -m deepsight.cot CLIPS_DIR [--annotator scene|chat] ...`.
"""

from deepsight.cot.annotators import (
    Annotator,
    AnnotatorError,
    ChatAnnotator,
    ChatConfig,
    FrameContext,
    MissingSceneLabelsError,
    SceneLabelAnnotator,
    describe_motion,
)
from deepsight.cot.format_filter import REASONS, FilterConfig, check_format, classify
from deepsight.cot.pipeline import (
    CotConfig,
    CotIndex,
    CotRecord,
    CotReport,
    CotTargets,
    annotate_clips,
    build_cot_index,
    make_annotator,
)

__all__ = [
    "REASONS", "Annotator", "AnnotatorError", "ChatAnnotator", "ChatConfig", "CotConfig", "CotIndex",
    "CotRecord", "CotReport", "CotTargets", "FilterConfig", "FrameContext", "MissingSceneLabelsError",
    "SceneLabelAnnotator", "annotate_clips", "build_cot_index", "check_format", "classify",
    "describe_motion", "make_annotator",
]
