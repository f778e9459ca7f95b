"""The text parts of a sample (Eq. 1's T_ego and T_target), in one place.

The processor writes them into every sequence and the tiny tokenizer is trained on them,
so both read these functions.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

# CARLA RoadOption ids (docs/data_format.md) -> words
COMMANDS = {-1: "void", 1: "turn left", 2: "turn right", 3: "go straight", 4: "follow lane",
            5: "change lane left", 6: "change lane right"}


def command_text(command: int) -> str:
    if command not in COMMANDS:
        raise ValueError(f"command: unknown RoadOption id {command!r}; expected one of {sorted(COMMANDS)}")
    return COMMANDS[command]


def _num(x: float, decimals: int, width: int = 2) -> str:
    """Sign and zero-padded integer digits, so each digit keeps its place: 5.2 -> '+05.2',
    -0.3 -> '-00.3', 12.36 -> '+12.4'. A model reading digits one by one (Qwen's tokenizer
    and ours split them) then finds the tens digit at the same place in every number;
    with free-width numbers a small model from scratch confuses 1.3 m/s with 13 m/s."""
    limit = 10**width - 10**-decimals
    v = round(min(max(float(x), -limit), limit), decimals)
    s = f"{abs(v):0{width + 1 + decimals if decimals else width}.{decimals}f}"
    return ("-" if v < 0 else "+") + s


def ego_text(speed: float | None, acceleration: Sequence[float] | None, target_point: Sequence[float],
             command: int, decimals: int = 1, past_waypoints: np.ndarray | None = None,
             far: tuple[Sequence[float], int] | None = None) -> str:
    """' speed +05.2 m/s, acceleration +00.1 -00.3, target +12.4 -01.0, command follow lane.'
    `far` (the far command point [2] and its command) adds ' far +48.0 -09.5 turn right.'.
    Speed and acceleration None (model.ego_motion off) leave out their clause.
    Values beyond +-99.9 are clamped (targets lie well inside)."""
    if (speed is None) != (acceleration is None):
        raise ValueError("speed and acceleration: give both or neither (model.ego_motion)")
    tx, ty = (_num(v, decimals) for v in target_point)
    motion = ""
    if speed is not None:
        ax, ay = (_num(v, decimals) for v in acceleration)
        motion = f" speed {_num(speed, decimals)} m/s, acceleration {ax} {ay},"
    s = f"{motion} target {tx} {ty}, command {command_text(command)}."
    if far is not None:
        (fx, fy), fc = far
        s += f" far {_num(fx, decimals)} {_num(fy, decimals)} {command_text(fc)}."
    if past_waypoints is not None:
        pts = "; ".join(f"{_num(x, decimals)} {_num(y, decimals)}" for x, y in np.asarray(past_waypoints))
        s += f" past {pts}."
    return s


EGO_SCALES = (10.0, 5.0, 5.0, 20.0, 20.0)  # speed m/s, acceleration m/s^2 (x, y), target m (x, y)
FAR_SCALE = 50.0  # m: the far command point lies about 50 m ahead
EGO_DIM = len(EGO_SCALES) + len(COMMANDS)


def ego_dim(far: bool = False) -> int:
    """Length of `ego_vector`, with or without the far command point."""
    return EGO_DIM + (2 + len(COMMANDS) if far else 0)


def _onehot(command: int) -> np.ndarray:
    command_text(command)  # validates the id
    onehot = np.zeros(len(COMMANDS))
    onehot[sorted(COMMANDS).index(command)] = 1.0
    return onehot


def ego_vector(speed: float | None, acceleration: Sequence[float] | None, target_point: Sequence[float],
               command: int, far: tuple[Sequence[float], int] | None = None) -> np.ndarray:
    """The ego text's numbers for model.ego_embedding: [ego_dim(far is not None)] float32,
    the values over rough scales of their range (speed / 10 m/s, ...) then the command
    one-hot; with `far`, then the far point / 50 m and its command one-hot. Speed and
    acceleration None (model.ego_motion off) are 0 in every sample: the vector keeps its
    layout and carries nothing of the ego's motion."""
    motion = [0.0, 0.0, 0.0] if speed is None else [speed, *acceleration]
    values = np.array([*motion, *target_point], dtype=np.float64) / EGO_SCALES
    parts = [values, _onehot(command)]
    if far is not None:
        parts += [np.asarray(far[0], dtype=np.float64) / FAR_SCALE, _onehot(int(far[1]))]
    return np.concatenate(parts).astype(np.float32)


# words the tiny tokenizer should see as whole tokens: scene cues and expert actions of
# docs/data_format.md (the CoT annotator's vocabulary) and general driving words
SCENE_WORDS = (
    "emergency vehicle", "construction zone", "parked obstacle", "blocked lane", "oncoming traffic",
    "stop sign", "red light", "yellow light", "green light", "walker crossing", "lead vehicle braking",
    "cut in", "merging traffic", "junction", "follow lane", "accelerate", "decelerate", "stop",
    "overtake left", "overtake right", "return to lane", "yield emergency", "wait gap", "turn left",
    "turn right", "lane change left", "lane change right", "pedestrian", "vehicle", "cyclist", "cone",
    "barrier", "traffic light", "ahead", "behind", "left", "right", "slow down", "keep speed",
    "because", "the ego", "should", "must", "then", "yield", "wait", "clear", "safe", "hazard",
)


def tokenizer_corpus(prompt: str, decimals: int, lines: int = 3000, seed: int = 0, far: bool = False) -> list[str]:
    """A deterministic training corpus for the tiny BPE: the prompt, ego texts over the
    plausible value ranges (`far`: with the far command point, drawn from a second stream
    so the corpus without it stays as it was), and the scene vocabulary in short sentences."""
    rng = np.random.default_rng(seed)
    far_rng = np.random.default_rng(seed + 1)
    out = [prompt, " cameras:", " history:"]
    for _ in range(lines):
        f = (far_rng.uniform(-80, 80, 2), int(far_rng.choice(list(COMMANDS)))) if far else None
        out.append(ego_text(rng.uniform(0, 35), rng.uniform(-8, 8, 2), rng.uniform(-80, 80, 2),
                            int(rng.choice(list(COMMANDS))), decimals, rng.uniform(-60, 5, (4, 2)), f))
    for i in range(lines // 3):
        a, b, c = (SCENE_WORDS[j] for j in rng.integers(0, len(SCENE_WORDS), 3))
        out.append(f"Hard. {a.capitalize()} {b}, so {c}." if i % 2 else f"{a} ahead; {b} then {c}.")
    return out
