"""Format filter and classify: the two rule-based stages after the annotator (paper, App. A).

The raw annotation (what an annotator returns, see `deepsight.cot` for the format) is

    Action: <current motion inferred from history>
    Complexity: simple            |  Complexity: complex - <why external knowledge is needed>
    Summary: <short decision>     |  Summary: <the key reasoning and the decision>

`check_format` accepts it or rejects it with a reason code (`REASONS`), including the
paper's two error types: judged simple but still reasoning (`simple_with_reasoning`), and
judged complex but without reasoning (`complex_without_reasoning` for an empty or trivial
summary, `complex_without_justification` for a bare "complex" with no why). What a
simple summary may hold is a short decision: at most `simple_max_words` words, one
sentence, none of the connectives of an explanation ("because", "so", "must", ...).
`classify` turns an accepted annotation into the training target: simple -> None (the
placeholder), complex -> the summary alone, whitespace-normalised and capped at
`max_chars` (cut at a sentence boundary; the cut is flagged so it can be counted).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

PARTS = ("action", "complexity", "summary")

# Reason codes, one per way a raw annotation can fail (the report counts them by code).
REASONS = {
    "empty": "the annotation is empty",
    "preamble": "text before the Action part",
    "missing_part": "a part (Action / Complexity / Summary) is absent",
    "duplicate_part": "a part appears more than once",
    "out_of_order": "the parts are not in the order Action, Complexity, Summary",
    "empty_part": "a part has no content",
    "unknown_action": "the Action part names no motion (accelerating, cruising, ...)",
    "bad_complexity": "the Complexity part has no (un-negated) 'simple' or 'complex'",
    "simple_with_reasoning": "judged simple but still gives reasoning",
    "complex_without_justification": "judged complex but says nothing about why",
    "complex_without_reasoning": "judged complex but the summary is empty or trivial",
}

# A header: optional list numbering at a line start ("2.", "(3)"), optional markdown bold
# around the word, then a colon (and maybe the closing bold).
_HEADER = re.compile(
    r"(?:^[ \t>#*-]*\(?[1-3]\)?\.?[ \t]*)?(?<![A-Za-z])\*{0,2}(action|complexity|summary)\*{0,2}\s*:\*{0,2}",
    re.I | re.M,
)
_DECOR = re.compile(r"[\s*#>-]*")  # markdown left between parts: bullets, bold, rules
_THINK = re.compile(r"^\s*<think>.*?</think>", re.S | re.I)
# Words that name a motion: the Action part must contain one.
MOTION_WORDS = re.compile(
    r"accelerat|speeding up|cruis|steady|constant speed|maintain|decelerat|slowing|brak|"
    r"stopp|standing still|stationary|halt|starting|pulling away|turning|moving|driving|"
    r"revers|chang\w* lanes?|lane change|creeping|idle|waiting",
    re.I,
)
# Connectives that mark an explanation: a "simple" summary must not contain them.
_REASONING = re.compile(
    r"\b(because|since|so|therefore|thus|hence|due to|as a result|in order to|requires?|"
    r"must|need(?:s|ed)? to|which|given|otherwise|reason)\b",
    re.I,
)
_LABEL = re.compile(r"\b(simple|complex)\b", re.I)
_NEGATED = re.compile(r"\b(not|no|non|neither|nor)[\s-]+(a\s+|an\s+)?$", re.I)
_FILLER = re.compile(r"((the|this|it|that)\s*)?((scene|situation|case|drive|driving|decision|frame)\s*)?"
                     r"((is|looks|seems|appears)\s*)?(considered\s*)?((a|an|as|to be)\s*)*", re.I)
_PUNCT = " -:;,.!*\"'`\u2013\u2014\t\n"
_TRIVIAL = {"", "none", "n/a", "na", "nothing", "no", "null", "-", "--", "...", "same as above",
            "see above", "complex", "simple", "no reasoning", "not applicable", "tbd"}


@dataclass(frozen=True)
class FilterConfig:
    """Thresholds of the rule-based filter (words are whitespace-separated tokens)."""

    simple_max_words: int = 16  # a simple summary is a short decision, not an explanation
    complex_min_words: int = 5  # fewer words cannot carry a reason and a decision


@dataclass(frozen=True)
class ParsedCot:
    """The three parts of an accepted annotation (text as written, stripped)."""

    action: str
    complexity: str  # the whole part, label first ("complex - a siren ...")
    summary: str
    complex: bool


@dataclass(frozen=True)
class FilterResult:
    """`ok` with the parsed parts, or a reason code from `REASONS` with a human detail."""

    ok: bool
    reason: str  # "ok" or a key of REASONS
    detail: str = ""
    parsed: ParsedCot | None = None


@dataclass(frozen=True)
class CotTarget:
    """What training sees: `cot` None for simple (the placeholder), else the summary."""

    complex: bool
    cot: str | None
    truncated: bool = False


def _reject(reason: str, detail: str = "") -> FilterResult:
    return FilterResult(False, reason, detail or REASONS[reason])


def _clean(part: str) -> str:
    """Strip the markdown a model puts around a part (bold markers, bullets, rules)."""
    return part.strip().strip("*#>-").strip()


def _words(text: str) -> list[str]:
    return re.findall(r"[\w'/-]+", text)


def split_parts(raw: str) -> dict[str, str] | FilterResult:
    """The three parts (name -> content), or the structural reason they cannot be had."""
    text = _THINK.sub("", raw)  # a thinking model's hidden reasoning is not the answer
    heads = list(_HEADER.finditer(text))
    if not heads:
        return _reject("missing_part", "no Action / Complexity / Summary header")
    if _DECOR.fullmatch(text[: heads[0].start()]) is None:
        return _reject("preamble", f"text before the first part: {text[: heads[0].start()][:60]!r}")
    order = [h.group(1).lower() for h in heads]
    for name in PARTS:
        if order.count(name) > 1:
            return _reject("duplicate_part", f"{name!r} appears {order.count(name)} times")
    missing = [p for p in PARTS if p not in order]
    if missing:
        return _reject("missing_part", f"missing {', '.join(missing)}")
    if order != list(PARTS):
        return _reject("out_of_order", f"found {' / '.join(order)}")
    ends = [h.start() for h in heads[1:]] + [len(text)]
    return {name: _clean(text[h.end() : end]) for name, h, end in zip(order, heads, ends, strict=True)}


def check_format(raw: str | None, cfg: FilterConfig | None = None) -> FilterResult:
    """Accept a raw annotation or say why not (a reason code of `REASONS`)."""
    cfg = cfg or FilterConfig()
    if raw is None or not raw.strip():
        return _reject("empty")
    parts = split_parts(raw)
    if isinstance(parts, FilterResult):
        return parts
    for name in PARTS:
        if not parts[name]:
            return _reject("empty_part", f"the {name} part is empty")
    if not MOTION_WORDS.search(parts["action"]):
        return _reject("unknown_action", f"Action: {parts['action'][:60]!r}")

    # The paper's rule: the label is the word "simple" or "complex" in this part (the
    # first one; a justification may mention the other). Filler before it ("The scene
    # is") is not reasoning; anything else before or after it is.
    part = parts["complexity"]
    m = _LABEL.search(part)
    if m is None or _NEGATED.search(part[: m.start()]):
        return _reject("bad_complexity", f"Complexity: {part[:60]!r}")
    is_complex = m.group(1).lower() == "complex"
    before = part[: m.start()].strip(_PUNCT)
    why = " ".join(x for x in (before if not _FILLER.fullmatch(before) else "", part[m.end():].strip(_PUNCT)) if x)
    summary = parts["summary"]
    if not is_complex:
        if why:
            return _reject("simple_with_reasoning", f"the Complexity part explains: {why[:60]!r}")
        n = len(_words(summary))
        sentences = [s for s in re.split(r"(?<=[.!?;])\s+", summary) if s.strip()]
        cue = _REASONING.search(summary)
        if n > cfg.simple_max_words or len(sentences) > 1 or cue:
            what = f"uses {cue.group(0)!r}" if cue else f"{n} words, {len(sentences)} sentences"
            return _reject("simple_with_reasoning", f"the summary reasons ({what})")
    else:
        if not why:
            return _reject("complex_without_justification")
        if summary.strip(" .!").lower() in _TRIVIAL or len(_words(summary)) < cfg.complex_min_words:
            return _reject("complex_without_reasoning", f"Summary: {summary[:60]!r}")
    parsed = ParsedCot(parts["action"], parts["complexity"], summary, is_complex)
    return FilterResult(True, "ok", "", parsed)


def normalise(text: str) -> str:
    """One space between words; no markdown emphasis; no surrounding quotes."""
    text = re.sub(r"\*{1,2}([^*]+)\*{1,2}", r"\1", text)
    return re.sub(r"\s+", " ", text).strip().strip("\"'`").strip()


def truncate(text: str, max_chars: int) -> tuple[str, bool]:
    """Cap `text` at `max_chars`, cutting after the last whole sentence that fits; when not
    even the first sentence fits, cut at the last word boundary and end with a period."""
    if len(text) <= max_chars:
        return text, False
    kept = ""
    for sentence in re.split(r"(?<=[.!?])\s+", text):
        joined = f"{kept} {sentence}".strip()
        if len(joined) > max_chars:
            break
        kept = joined
    if not kept:
        cut = text[: max_chars - 1]
        kept = (cut.rsplit(" ", 1)[0] if " " in cut else cut).rstrip(",;: ") + "."
    return kept, True


def classify(parsed: ParsedCot, max_chars: int) -> CotTarget:
    """Simple -> None (placeholder token); complex -> the normalised, capped summary."""
    if not parsed.complex:
        return CotTarget(False, None)
    text, cut = truncate(normalise(parsed.summary), max_chars)
    return CotTarget(True, text, cut)
