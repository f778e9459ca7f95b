"""Annotators: one frame in, one raw three-part reasoning out (format in `deepsight.cot`).

An annotator is anything with `name`, `version`, `fingerprint()` and
`annotate(frame: FrameContext) -> str` (`Annotator` below). Two are provided:

- `SceneLabelAnnotator` (default): writes the reasoning from the embedded world's
  privileged `scene_labels` (cues, expert action) and the ego's own speed history. The
  language is varied but deterministic (seeded by clip name and frame). Long-tail cues
  (`LONG_TAIL_CUES`) make a frame complex; everything else is simple.
- `ChatAnnotator`: asks an OpenAI-compatible `/v1/chat/completions` server (the paper
  used Qwen3-VL-235B) with the front camera now and a few history frames as base64 data
  URLs, through the `openai` client (the optional `chat` extra: `pip install -e ".[chat]"`),
  which retries timeouts, connection errors, 408/409/429 and 5xx with its own exponential
  backoff (honouring Retry-After). What still fails raises `AnnotatorError` with a code;
  the pipeline counts them.
"""

from __future__ import annotations

import base64
import hashlib
import json
import logging
import math
import os
import random
import urllib.parse
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from deepsight.conventions import CONTEXT_CUES, CUES, EXPERT_ACTIONS, LONG_TAIL_CUES
from deepsight.geometry import wrap_angle

log = logging.getLogger(__name__)

# CARLA RoadOption ids (command_near) in words, for the chat prompt.
COMMANDS = {
    -1: "no command", 1: "turn left at the next junction", 2: "turn right at the next junction",
    3: "go straight through the next junction", 4: "follow the lane",
    5: "change to the left lane", 6: "change to the right lane",
}


class AnnotatorError(RuntimeError):
    """One frame could not be annotated (a network or server failure): counted, not fatal."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code  # timeout | network | http_<status> | malformed_response


class MissingSceneLabelsError(ValueError):
    """A clip has no privileged `scene_labels` (e.g. real Bench2Drive): use the chat annotator."""


@dataclass
class FrameContext:
    """Everything an annotator may look at for one frame; images are read only on demand."""

    clip: Path
    frame: int
    anno: dict[str, Any]
    history_speeds: list[float]  # m/s at frames t-H .. t, oldest first (the last is frame t)
    history_thetas: list[float]  # yaw (rad) at the same frames
    hz: float = 10.0
    # the clip's own image lookup (Clip.image_path: a nuScenes scene keeps its JPEGs under
    # samples/, not in a clip folder); None: <clip>/camera/<camera>/<frame>.jpg
    image_file: Callable[[str, int], Path] | None = field(default=None, repr=False, compare=False)
    _images: dict[tuple[str, int], bytes] = field(default_factory=dict, repr=False, compare=False)

    @property
    def anno_path(self) -> Path:
        return self.clip / "anno" / f"{self.frame:05d}.json.gz"

    def image_path(self, camera: str = "rgb_front", frame: int | None = None) -> Path:
        frame = self.frame if frame is None else frame
        if self.image_file is not None:
            return self.image_file(camera, frame)
        return self.clip / "camera" / camera / f"{frame:05d}.jpg"

    def image_bytes(self, camera: str = "rgb_front", frame: int | None = None) -> bytes:
        """The encoded JPEG of `camera` at `frame` (default: this frame), read once."""
        key = (camera, self.frame if frame is None else frame)
        if key not in self._images:
            path = self.image_path(*key)
            if not path.is_file():
                raise FileNotFoundError(f"{path}: camera image missing (needed by the annotator)")
            self._images[key] = path.read_bytes()
        return self._images[key]


@runtime_checkable
class Annotator(Protocol):
    """Writes the raw three-part reasoning of one frame."""

    name: str
    version: str  # bump when the prompt / templates change: it invalidates the cache

    def fingerprint(self) -> dict[str, Any]:
        """Every setting that changes the output (never a secret): part of the cache key."""
        ...

    def annotate(self, frame: FrameContext) -> str: ...


# --------------------------------------------------------------------------- motion

STOP_SPEED = 0.3  # m/s: below this the ego counts as standing
TREND_ACCEL = 0.4  # m/s^2: least-squares speed slope beyond which speed is changing
HARD_BRAKE = -3.0  # m/s^2
TURN_ANGLE = math.radians(10.0)  # heading change over the window that counts as a turn
TURN_SPEED = 1.0  # m/s: slower than this, heading noise is not a turn


@dataclass(frozen=True)
class Motion:
    """The ego's current motion as read from its own history (never from privileged labels)."""

    label: str  # stopped | stopping | starting | accelerating | cruising | decelerating | braking_hard | moving
    turn: str  # "" | "left" | "right"
    v_then: float  # m/s at the start of the window
    v_now: float  # m/s now
    accel: float  # m/s^2, least-squares slope of speed over the window (0 with < 3 samples)
    span_s: float  # window length in seconds


def describe_motion(speeds: list[float], thetas: list[float], hz: float) -> Motion:
    """Classify the speed trend (least-squares slope) and heading change of a history window.

    Yaw follows CARLA: positive turns from x toward y (y to the right), so a growing yaw
    is a right turn."""
    if not speeds or len(speeds) != len(thetas):
        raise ValueError(f"need matching speed/yaw histories, got {len(speeds)} and {len(thetas)}")
    n, v_now, v_then = len(speeds), speeds[-1], speeds[0]
    span = (n - 1) / hz
    accel = 0.0
    if n >= 3:
        t = [i / hz for i in range(n)]
        tm, vm = sum(t) / n, sum(speeds) / n
        accel = sum((a - tm) * (b - vm) for a, b in zip(t, speeds, strict=True)) / sum((a - tm) ** 2 for a in t)
    if v_now < STOP_SPEED:
        label = "stopped" if max(speeds) < 2 * STOP_SPEED else "stopping"
    elif n < 3:
        label = "moving"
    elif min(speeds) < STOP_SPEED and accel > TREND_ACCEL:
        label = "starting"
    elif accel <= HARD_BRAKE:
        label = "braking_hard"
    elif accel <= -TREND_ACCEL:
        label = "decelerating"
    elif accel >= TREND_ACCEL:
        label = "accelerating"
    else:
        label = "cruising"
    dyaw = 0.0
    for a, b in zip(thetas, thetas[1:], strict=False):  # unwrap step by step
        dyaw += wrap_angle(b - a)
    turn = ""
    if abs(dyaw) > TURN_ANGLE and v_now > TURN_SPEED:
        turn = "right" if dyaw > 0 else "left"
    return Motion(label, turn, v_then, v_now, accel, span)


_MOTION_TEXT = {
    "stopped": ["stopped, standing still for the last {span:.1f} s",
                "stationary: the ego has not moved over the last {span:.1f} s"],
    "stopping": ["decelerating to a stop, from {v_then:.1f} m/s to standstill",
                 "braking to a halt over the last {span:.1f} s, down from {v_then:.1f} m/s"],
    "starting": ["starting off from a standstill, now at {v_now:.1f} m/s",
                 "pulling away from a stop, up to {v_now:.1f} m/s"],
    "accelerating": ["accelerating from {v_then:.1f} to {v_now:.1f} m/s over the last {span:.1f} s",
                     "speeding up: {v_then:.1f} m/s {span:.1f} s ago, {v_now:.1f} m/s now"],
    "cruising": ["cruising at a steady {v_now:.1f} m/s",
                 "holding a constant speed of about {v_now:.1f} m/s"],
    "decelerating": ["decelerating from {v_then:.1f} to {v_now:.1f} m/s over the last {span:.1f} s",
                     "slowing down: {v_then:.1f} m/s {span:.1f} s ago, {v_now:.1f} m/s now"],
    "braking_hard": ["braking hard, from {v_then:.1f} to {v_now:.1f} m/s in {span:.1f} s",
                     "decelerating sharply ({accel:.1f} m/s^2), now at {v_now:.1f} m/s"],
    "moving": ["moving at {v_now:.1f} m/s (too little history to tell a trend)"],
}


def motion_text(m: Motion, rng: random.Random) -> str:
    text = rng.choice(_MOTION_TEXT[m.label]).format(span=m.span_s, v_then=m.v_then, v_now=m.v_now, accel=m.accel)
    if m.turn:
        text += rng.choice([f", turning {m.turn}", f" while turning {m.turn}"])
    return text


# --------------------------------------------------------------------------- scene labels

# What each long-tail cue is, for the summary ({at}: where it is, from `details` if given).
_SITUATION = {
    "emergency_vehicle": ["an emergency vehicle with its siren on is approaching{at}",
                          "a siren vehicle is coming up{at}"],
    "walker_crossing": ["a pedestrian is crossing the road{at}",
                        "a walker is stepping onto the road{at}"],
    "red_light": ["the traffic light{at} is red", "the signal{at} shows red"],
    "stop_sign": ["a stop sign governs the junction{at}", "there is a stop sign{at}"],
    "lead_vehicle_braking": ["the lead vehicle{at} is braking hard",
                             "the car in front{at} is stopping abruptly"],
    "cut_in": ["a vehicle is cutting into the ego lane{at}",
               "a car from the next lane is squeezing in{at}"],
    "construction_zone": ["a construction zone with cones closes part of the lane{at}",
                          "cones and barriers of a work zone block the lane{at}"],
    "blocked_lane": ["the ego lane is blocked{at}", "an obstruction closes the ego lane{at}"],
    "parked_obstacle": ["a parked vehicle stands in the ego lane{at}",
                        "a stopped car occupies the lane{at}"],
}
_DEFAULT_AT = {"emergency_vehicle": " nearby"}  # others: " ahead"
# Why it needs more than lane following (the justification after "complex -").
_WHY = {
    "emergency_vehicle": ["a siren vehicle approaches; social convention and traffic law require making room for it, which plain lane following would not do",
                          "emergency vehicles have priority by law, so the ego must recognise the siren and clear a path"],
    "walker_crossing": ["a pedestrian on the road has right of way, and their intent and path must be anticipated",
                        "vulnerable road users crossing need reasoning about where they will walk next"],
    "red_light": ["a red signal requires stopping before the stop line until it turns green, even on a free road",
                  "the traffic-light rule overrides the empty road ahead: red means stop at the line"],
    "stop_sign": ["a stop sign requires a full stop at the line before proceeding, even when the junction looks clear",
                  "the rule at a stop sign is a complete stop and yielding before entering the junction"],
    "lead_vehicle_braking": ["the lead vehicle brakes hard, and only an early, firm response avoids a rear-end collision",
                             "a sudden stop ahead calls for an emergency decision rather than routine gap keeping"],
    "cut_in": ["a vehicle is merging into the ego lane at a short gap; its intent must be read early to keep a safe distance",
               "a cut-in changes who leads the lane, so the ego must judge the other driver's intent and yield space"],
    "construction_zone": ["cones mark a work zone that is not on the map; they must be read as a closed lane and passed with care",
                          "a construction zone changes the usable road, which needs knowledge of work-zone rules beyond lane following"],
    "blocked_lane": ["the lane is blocked, and passing means borrowing the opposite lane, which is only safe in a gap of oncoming traffic",
                     "a blocked lane cannot be solved by following it: the ego must plan a legal detour around the obstruction"],
    "parked_obstacle": ["a parked vehicle occupies the lane; passing it requires leaving the lane, possibly into the opposite lane, with care for oncoming traffic",
                        "the lane ahead is not drivable past the parked car, so the ego must decide when and where to go around it"],
}
_CONTEXT = {
    "oncoming_traffic": "oncoming traffic must be watched", "junction": "the ego is at a junction",
    "merging_traffic": "traffic is merging nearby", "yellow_light": "the light is yellow",
    "green_light": "the light is green",
}
# The expert's decision, as the end of a complex summary.
_DECISION = {
    "follow_lane": ["keep the lane and watch it closely", "continue in the lane with caution"],
    "accelerate": ["proceed and accelerate smoothly", "pick up speed again carefully"],
    "decelerate": ["slow down and be ready to stop", "ease off and reduce speed"],
    "stop": ["come to a stop and wait", "stop and hold until the way is clear"],
    "overtake_left": ["borrow the left lane to pass once the way is clear", "go around on the left when there is a safe gap"],
    "overtake_right": ["pass on the right once the way is clear", "go around on the right when it is safe"],
    "return_to_lane": ["return to the original lane once past it", "merge back into the ego lane"],
    "yield_emergency": ["move aside and let it pass", "pull over to make room and let it go by"],
    "wait_gap": ["wait for a safe gap before going", "hold back until a gap opens"],
    "turn_left": ["turn left carefully", "take the left turn slowly"],
    "turn_right": ["turn right carefully", "take the right turn slowly"],
    "lane_change_left": ["change to the left lane", "move over to the left lane"],
    "lane_change_right": ["change to the right lane", "move over to the right lane"],
}
# A simple frame's summary: a short decision with no explanation (the filter checks it).
_SIMPLE = {
    "follow_lane": ["Keep the lane and hold the current speed.", "Follow the lane at a steady pace.",
                    "Stay in lane and keep a safe gap."],
    "accelerate": ["Speed up smoothly along the lane.", "Accelerate gently and keep the lane."],
    "decelerate": ["Ease off and slow down gently.", "Slow down smoothly in the lane."],
    "stop": ["Stop and hold position.", "Come to a smooth stop."],
    "overtake_left": ["Pass the slower vehicle on the left.", "Overtake on the left."],
    "overtake_right": ["Pass the slower vehicle on the right.", "Overtake on the right."],
    "return_to_lane": ["Return to the original lane.", "Merge back into the lane."],
    "yield_emergency": ["Move aside and let the vehicle pass.", "Keep to the side of the lane."],
    "wait_gap": ["Wait for a gap in traffic.", "Hold position and wait for a gap."],
    "turn_left": ["Take the left turn at a moderate speed.", "Turn left along the route."],
    "turn_right": ["Take the right turn at a moderate speed.", "Turn right along the route."],
    "lane_change_left": ["Change to the left lane smoothly.", "Move over to the left lane."],
    "lane_change_right": ["Change to the right lane smoothly.", "Move over to the right lane."],
}
_SUMMARY = ["{situation}; {decision}.", "{situation}, so {decision}.", "Since {situation}, {decision}.",
            "{decision}: {situation}."]


def _at(cue: str, details: dict[str, Any]) -> str:
    """Where the cue is, from optional `details[cue] = {"position": ..., "distance": m}`."""
    d = details.get(cue)
    d = d if isinstance(d, dict) else {}
    pos, dist = d.get("position"), d.get("distance")
    side = {"behind": "behind", "ahead": "ahead", "left": "on the left", "right": "on the right"}.get(pos)
    if isinstance(dist, int | float) and not isinstance(dist, bool):
        return f" about {dist:.0f} m {side or 'ahead'}"
    if side:
        return " from behind" if side == "behind" and cue == "emergency_vehicle" else f" {side}"
    return _DEFAULT_AT.get(cue, " ahead")


def _cap(text: str) -> str:
    return text[:1].upper() + text[1:]


def seeded_rng(clip: Path, frame: int, salt: str = "") -> random.Random:
    """Deterministic per clip name (not path: moving the data keeps the text) and frame."""
    digest = hashlib.sha256(f"{salt}/{clip.name}/{frame}".encode()).digest()
    return random.Random(int.from_bytes(digest[:8], "big"))


class SceneLabelAnnotator:
    """Writes the reasoning from privileged scene labels; the action from the ego history."""

    name = "scene"
    version = "scene-v1"

    def __repr__(self) -> str:
        return f"SceneLabelAnnotator(version={self.version!r})"

    def fingerprint(self) -> dict[str, Any]:
        return {"stop_speed": STOP_SPEED, "trend_accel": TREND_ACCEL, "hard_brake": HARD_BRAKE,
                "turn_angle": TURN_ANGLE, "turn_speed": TURN_SPEED}

    def labels(self, frame: FrameContext) -> tuple[list[str], str, dict[str, Any]]:
        """Validated (cues, expert_action, details) of a frame; errors name the file and key."""
        where = frame.anno_path
        sl = frame.anno.get("scene_labels")
        if sl is None:
            raise MissingSceneLabelsError(
                f"{frame.clip}: {where.name} has no 'scene_labels' (not an embedded-world clip, e.g. real "
                "Bench2Drive): the scene annotator needs them; use the chat annotator (--annotator chat)")
        if not isinstance(sl, dict):
            raise ValueError(f"{where}: 'scene_labels' must be an object, got {type(sl).__name__}")
        cues, action, details = sl.get("cues"), sl.get("expert_action"), sl.get("details", {})
        if not isinstance(cues, list) or not all(isinstance(c, str) for c in cues):
            raise ValueError(f"{where}: 'scene_labels.cues' must be a list of cue names, got {cues!r}")
        unknown = [c for c in cues if c not in CUES]
        if unknown:
            raise ValueError(f"{where}: unknown cue(s) {unknown} in 'scene_labels.cues' (known: {', '.join(CUES)})")
        if action not in EXPERT_ACTIONS:
            raise ValueError(f"{where}: 'scene_labels.expert_action' {action!r} is not one of {', '.join(EXPERT_ACTIONS)}")
        if not isinstance(details, dict):
            raise ValueError(f"{where}: 'scene_labels.details' must be an object, got {type(details).__name__}")
        return cues, action, details

    def annotate(self, frame: FrameContext) -> str:
        cues, action, details = self.labels(frame)
        rng = seeded_rng(frame.clip, frame.frame, self.version)
        motion = motion_text(describe_motion(frame.history_speeds, frame.history_thetas, frame.hz), rng)
        hard = [c for c in LONG_TAIL_CUES if c in cues]  # priority order
        if not hard:
            return f"Action: {motion}.\nComplexity: simple\nSummary: {rng.choice(_SIMPLE[action])}"
        lead, others = hard[0], hard[1:]
        why = rng.choice(_WHY[lead])
        if others:
            why += "; also, " + " and ".join(rng.choice(_SITUATION[c]).format(at=_at(c, details)) for c in others)
        context = [_CONTEXT[c] for c in CONTEXT_CUES if c in cues]
        if context:
            why += "; besides, " + " and ".join(context)
        situation = rng.choice(_SITUATION[lead]).format(at=_at(lead, details))
        summary = rng.choice(_SUMMARY).format(situation=situation, decision=rng.choice(_DECISION[action]))
        return f"Action: {motion}.\nComplexity: complex - {why}.\nSummary: {_cap(summary)}"


# --------------------------------------------------------------------------- chat

SYSTEM_PROMPT = (
    "You are an expert driving instructor who annotates camera footage for training an "
    "autonomous-driving model. You answer exactly in the requested format."
)
USER_PROMPT = """\
The images are the ego vehicle's front camera: {history} and then the current frame (last image). \
The route command is: {command}.

Answer in exactly three parts, each on its own line, in this order, and write nothing else:
Action: the ego vehicle's current motion (accelerating, cruising, decelerating, stopped, starting, \
turning left or right), inferred only from how the surroundings move between the earlier frames \
and the current frame.
Complexity: the word simple or the word complex. A scene is complex when a safe decision needs \
traffic rules, social convention or knowledge beyond following the lane and the car ahead, for \
example: an emergency vehicle with a siren nearby; a construction zone, cones or barriers; a stop \
sign; a red traffic light; a pedestrian or cyclist crossing or about to cross; a lane blocked by a \
parked or broken-down vehicle or an accident, where passing means borrowing the opposite lane; a \
vehicle cutting in; a lead vehicle braking hard. Plain lane following, following traffic, turning \
on a free road or waiting in a queue is simple. If simple, write only "simple". If complex, write \
"complex - " and then one sentence on why external knowledge is needed.
Summary: if simple, a short decision of at most 12 words with no explanation (for example: Keep \
the lane and hold the current speed.). If complex, one or two sentences with the key reasoning and \
the decision (for example: An emergency vehicle is approaching from behind; move aside and let it pass.).\
"""


@dataclass(frozen=True)
class ChatConfig:
    """Where and how to ask the chat model. The key itself is never stored here."""

    url: str = "http://127.0.0.1:8000/v1"  # base URL; "/chat/completions" is appended
    model: str = "Qwen3-VL-235B-A22B-Instruct"
    api_key_env: str | None = "DEEPSIGHT_COT_API_KEY"  # None: the server needs no key
    timeout_s: float = 60.0
    retries: int = 3  # extra attempts after the first (the openai client's max_retries)
    camera: str = "rgb_front"
    history_offsets: tuple[int, ...] = (20, 10, 5)  # 10 Hz frames before t (2.0, 1.0, 0.5 s; scaled to the clip's rate)
    max_tokens: int = 400
    temperature: float = 0.0


def display_url(url: str) -> str:
    """The URL without user:password or query (either may hold a credential), for logs."""
    p = urllib.parse.urlsplit(url)
    host = f"[{p.hostname}]" if ":" in (p.hostname or "") else p.hostname or ""
    return urllib.parse.urlunsplit(p._replace(netloc=host + (f":{p.port}" if p.port else ""), query="", fragment=""))


class ChatAnnotator:
    """Annotates with a vision-language chat model behind an OpenAI-compatible endpoint."""

    name = "chat"
    version = "chat-v1"

    def __init__(self, cfg: ChatConfig) -> None:
        if not urllib.parse.urlsplit(cfg.url).hostname:
            raise ValueError(f"cot.chat.url {cfg.url!r} is not an http(s) URL")
        self.cfg = cfg
        parts = urllib.parse.urlsplit(cfg.url)
        path = parts.path.rstrip("/")
        if not path.endswith("/chat/completions"):
            path += "/chat/completions"
        self.endpoint = urllib.parse.urlunsplit(parts._replace(path=path))
        self._key: str | None = None  # held only in memory; never logged, cached or hashed
        if cfg.api_key_env:
            self._key = os.environ.get(cfg.api_key_env) or None
            if self._key is None:
                raise ValueError(
                    f"environment variable {cfg.api_key_env} (cot.chat.api_key_env) is not set: export "
                    "the API key there, or set cot.chat.api_key_env=null for a server without a key")
        try:
            import openai
        except ImportError as e:
            raise ImportError('the chat annotator needs the openai client: pip install -e ".[chat]"') from e
        self._openai = openai
        base = urllib.parse.urlunsplit(parts._replace(path=path[: -len("/chat/completions")]))
        self._client = openai.OpenAI(base_url=base, api_key=self._key or "none", timeout=cfg.timeout_s,
                                     max_retries=cfg.retries)
        # a server without a key gets no Authorization header at all (not the placeholder)
        self._headers = {} if self._key else {"Authorization": openai.Omit()}

    def __repr__(self) -> str:
        return f"ChatAnnotator(url={display_url(self.endpoint)!r}, model={self.cfg.model!r})"

    def fingerprint(self) -> dict[str, Any]:
        # What shapes the answer. Transport settings (url, timeout, retries) do not, and the
        # url may embed credentials, so they stay out of the key.
        cfg = asdict(self.cfg)
        keep = ("model", "camera", "history_offsets", "max_tokens", "temperature")
        prompt = hashlib.sha256((SYSTEM_PROMPT + USER_PROMPT).encode()).hexdigest()[:16]
        return {**{k: cfg[k] for k in keep}, "prompt_sha": prompt}

    def request_body(self, frame: FrameContext) -> dict[str, Any]:
        """The chat request: history frames (oldest first), then the current one."""
        # history_offsets are 10 Hz frames; a source at another rate (nuScenes' 2 Hz
        # keyframes) looks the same seconds back in its own frames
        offsets = sorted({f for f in (round(o * frame.hz / 10) for o in self.cfg.history_offsets)
                          if 0 < f <= frame.frame}, reverse=True)
        times = ", ".join(f"-{o / frame.hz:.1f} s" for o in offsets)
        history = f"{len(offsets)} earlier frames (at {times}, oldest first)" if offsets else "no earlier frames"
        command = frame.anno.get("command_near")
        if command not in COMMANDS:
            raise ValueError(f"{frame.anno_path}: 'command_near' {command!r} is not a RoadOption id {sorted(COMMANDS)}")
        content: list[dict[str, Any]] = [
            {"type": "text", "text": USER_PROMPT.format(history=history, command=COMMANDS[command])}]
        for f in [frame.frame - o for o in offsets] + [frame.frame]:
            b64 = base64.b64encode(frame.image_bytes(self.cfg.camera, f)).decode("ascii")
            content.append({"type": "image_url", "image_url": {"url": f"data:image/jpeg;base64,{b64}"}})
        return {
            "model": self.cfg.model,
            "messages": [{"role": "system", "content": SYSTEM_PROMPT}, {"role": "user", "content": content}],
            "max_tokens": self.cfg.max_tokens,
            "temperature": self.cfg.temperature,
        }

    def annotate(self, frame: FrameContext) -> str:
        reply = self._post(self.request_body(frame), f"{frame.clip.name}/{frame.frame}")
        try:
            content = reply["choices"][0]["message"]["content"]
            if isinstance(content, list):  # some servers return content parts
                content = "".join(p["text"] for p in content if p.get("type") == "text")
            if not isinstance(content, str):
                raise TypeError(f"content is {type(content).__name__}")
        except (KeyError, IndexError, TypeError, AttributeError) as e:
            raise AnnotatorError("malformed_response", self._scrub(
                f"{frame.clip.name}/{frame.frame}: no choices[0].message.content in the reply ({e!r})")) from e
        return content

    def _scrub(self, text: str) -> str:
        return text.replace(self._key, "***") if self._key else text

    def _post(self, body: dict[str, Any], where: str) -> dict[str, Any]:
        """The reply as a JSON object; the client has retried what is worth retrying, so a
        failure here is this frame's (AnnotatorError with a code)."""
        openai, url = self._openai, display_url(self.endpoint)
        try:
            raw = self._client.chat.completions.with_raw_response.create(**body, extra_headers=self._headers)
        except openai.APITimeoutError as e:  # before APIConnectionError: it is one
            raise AnnotatorError("timeout", f"{where}: no reply from {url} in {self.cfg.timeout_s} s ({e})") from e
        except openai.APIConnectionError as e:
            reason = e.__cause__ or e
            raise AnnotatorError("network", self._scrub(f"{where}: cannot reach {url} ({reason})")) from e
        except openai.APIStatusError as e:
            text = e.response.text[:200] if e.response is not None else "(no body)"
            raise AnnotatorError(f"http_{e.status_code}",
                                 self._scrub(f"{where}: HTTP {e.status_code} from {url}: {text}")) from e
        try:
            reply = json.loads(raw.http_response.text)
        except ValueError as e:
            raise AnnotatorError("malformed_response", f"{where}: reply from {url} is not JSON ({e})") from e
        if not isinstance(reply, dict):
            raise AnnotatorError("malformed_response", f"{where}: reply from {url} is not a JSON object")
        return reply
