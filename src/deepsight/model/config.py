"""Configuration records of the DeepSight model; the Hydra YAML in conf/ mirrors them.

Four records, one per Hydra group they come from: `ModelConfig` (the backbone and the
text/image layout, conf/model/, whose structured config `model_schema` it is), `WorldSpec` (the world-modelling target, given by the
target encoder, conf/world/), `ActionTokenConfig` (how waypoints become tokens) and
`LossWeights` (Eq. 5). `DeepSightConfig` bundles them; `DeepSightConfig.from_dict` builds
it from plain dicts (or OmegaConf nodes) and names any key it does not know.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore

from deepsight.config import ConfigError, from_dict, schema_node, to_plain

BACKBONES = ("tiny", "qwen2_5_vl_3b")
WORLD_MODES = ("features", "codes", "none")
ACTION_SCHEMES = ("grid", "pixel_offset")
ACTION_ORDERS = ("near_first", "far_first")




@dataclass
class ModelConfig:
    """The backbone and how a sample is laid out as one token sequence.

    The `tiny_*` sizes apply to `backbone="tiny"` only (random weights, CPU-trainable);
    `qwen2_5_vl_3b` always has the paper's architecture (Tables 9-10) and loads weights
    and tokenizer from `pretrained` (a local directory) when given.
    """

    backbone: str = "tiny"
    pretrained: str | None = None  # local Qwen2.5-VL directory; never a hub name
    dtype: str = "float32"  # float32 | bfloat16 | float16 (weights and activations)
    attn_implementation: str = "sdpa"  # sdpa | eager | flash_attention_2
    freeze_vision: bool = True  # paper: frozen vision encoder, fully trained LLM
    gradient_checkpointing: bool = False  # for 3B training
    # tiny backbone sizes (7 M parameters with the default grid vocabulary)
    tiny_hidden: int = 256
    tiny_layers: int = 4
    tiny_heads: int = 4
    tiny_kv_heads: int = 2
    tiny_intermediate: int = 512
    tiny_vision_hidden: int = 128
    tiny_vision_layers: int = 4
    tiny_vision_heads: int = 4
    tiny_vision_intermediate: int = 256
    # how a from-scratch backbone's action-token embeddings start: "fourier" (neighbouring
    # cells alike, see deepsight.fourier_action_embeddings) or "random"; with `pretrained`
    # the added rows keep transformers' mean initialisation, as in the paper's fine-tuning
    action_init: str = "fourier"
    # A random frozen vision tower (no `pretrained`) is drawn from this seed, not the run's:
    # every run then shares one "pretrained" tower, as runs of the real model share Qwen's,
    # and one cache of its features. None: drawn from the run seed like everything else.
    vision_seed: int | None = 0
    tiny_vocab: int = 1024  # byte-level BPE size (256 byte symbols + merges), before special tokens
    tokenizer_cache: str = "data/cache/tokenizer"  # tiny BPE files, one folder per hash
    # inputs (Eq. 1)
    image_height: int = 84  # resized to this; a multiple of patch 14 x merge 2 = 28
    image_width: int = 140
    history_frames: int = 4  # front camera at t-1 .. t-4 (0.5 s steps); 0 = none
    text_decimals: int = 1  # ego speed / acceleration / target point precision
    ego_past_waypoints: bool = False  # also write past_waypoints into the ego text
    # Also feed the ego state as numbers: one <|ego_state|> token after the ego text whose
    # embedding is an MLP of (speed, acceleration, target point, command). A pretrained LLM
    # reads the numbers in the text (the paper's input); a tiny one trained from scratch for
    # minutes cannot learn digit arithmetic, and without this ignores acceleration and target.
    ego_embedding: bool = True  # conf/model/qwen2_5_vl_3b.yaml turns it off
    # Also give the far command point (the route ~50 m ahead, Bench2Drive's x/y_command_far
    # and command_far) in the ego text and vector: the near target point shows a turn only
    # once the ego is in it, too late to slow down as the expert does.
    ego_far_route: bool = False
    # Show the ego's own motion (speed and acceleration) in the ego text and vector. Off, the
    # model plans from the cameras, history frames, target and command alone, in training and
    # driving alike: `python -m deepsight.drive.confusion` found the heads of a run with it on
    # reading the speed number instead of the image (causal confusion, de Haan et al. 2019):
    # the hazard head's "agent ahead" vanished at 8 m/s on every val sample that has one.
    ego_motion: bool = True
    prompt: str = "Drive: predict the future world, reason if needed, then plan 4 waypoints."
    # adaptive CoT (Sec. 3.3): off = no CoT span at all. Set from the cot group's
    # `cot.enabled` (train.model_config), never in the model group (its schema leaves it out)
    cot: bool = True
    max_cot_tokens: int = 48  # teacher-forced CoT is cut here (counted); generation stops here
    # A target-speed head (not in the paper; TCP's and TransFuser++'s answer to inertia): a
    # linear layer on the prompt's last hidden state, classifying the speed the label plan
    # asks of the follower (its mean speed over the 2 s) into 1 m/s bins 0 .. speed_max,
    # trained with two-hot cross-entropy (loss.speed); its expected value is
    # Prediction.speed, which `agent.speed=head|min` drives by. The decision to brake is
    # then one sharp classification, not the small difference between two 0.5 m cells of
    # the first waypoint token.
    speed_head: bool = False
    speed_max: int = 24  # m/s, the last bin (speeds above it count as it)
    # The speed head's label as a change of speed (not in the paper; the residual over
    # constant velocity): the plan's mean speed minus the ego's, in 1 m/s bins
    # -speed_max .. speed_max, and Prediction.speed the ego's speed plus the expected change.
    # The absolute label is the ego's own speed on most frames, so a head can score by
    # copying the speed number (`deepsight.drive.confusion`); the change is what the scene
    # asks for (slow for the car ahead, pull away at rest) and copying explains none of it.
    speed_residual: bool = False
    # A hazard head (not in the paper; an auxiliary perception loss as in TCP's and
    # TransFuser++'s auxiliary heads): two logits on the same hidden state, "an agent in the
    # ego lane within 15 m" and "the ego's light is red within 25 m"
    # (deepsight.data.scene_facts), trained with BCE (loss.hazard). The frozen tower's
    # tokens carry both (the linear probe); the loss asks the LLM to carry them to the
    # position where the plan and the speed head decide.
    hazard_head: bool = False
    # A scene head (not in the paper; the same kind of auxiliary loss, wider): one logit per
    # scene cue of the annotation (the facts the CoT text is written from: a walker crossing,
    # a lead braking, a cut-in, a junction, oncoming traffic, ...) and one for the expert's
    # decision to slow or stop (Bench2Drive's should_brake), BCE (loss.scene), on the same
    # hidden state: the hazard head's gain came where its flags name the hazard (a vehicle
    # ahead in the lane), and these name the junction, walker and obstacle cases too.
    scene_head: bool = False
    # Where the heads read. Off: the prompt's last hidden state, which sees the ego text too,
    # and `python -m deepsight.drive.confusion` found such heads reading the speed number
    # instead of the image (no car ahead at 8 m/s, one at rest). On: the hazard and scene
    # heads read the first camera's tokens (data.cameras' first: rgb_front by default; their
    # last hidden states, flattened), which causal attention keeps blind to the ego text,
    # and the speed head reads them beside the last hidden state: the image reaches the
    # decisions through one linear layer, as it reaches the linear probe that finds the
    # car ahead in it, not only through attention the LLM must first learn.
    heads_read_front: bool = False
    # A training option, not part of the network: with a frozen tower, read its outputs
    # from disk (deepsight.data.vision_cache) instead of recomputing them every step
    cache_vision: bool = True  # conf/model/qwen2_5_vl_3b.yaml turns it off (too large to keep)

    def __post_init__(self) -> None:
        if self.backbone not in BACKBONES:
            raise ConfigError(f"model.backbone={self.backbone!r}: expected one of {BACKBONES}")
        if self.dtype not in ("float32", "bfloat16", "float16"):
            raise ConfigError(f"model.dtype={self.dtype!r}: expected float32, bfloat16 or float16")
        if self.pretrained and self.backbone != "qwen2_5_vl_3b":
            raise ConfigError(f"model.pretrained={self.pretrained!r} needs backbone qwen2_5_vl_3b "
                              f"(the {self.backbone!r} backbone is always built from its config)")
        if self.action_init not in ("fourier", "random"):
            raise ConfigError(f"model.action_init={self.action_init!r}: expected 'fourier' or 'random'")
        for name in ("image_height", "image_width"):
            v = getattr(self, name)
            if v <= 0 or v % 28:
                raise ConfigError(f"model.{name}={v}: must be a positive multiple of 28 "
                                  "(patch 14 x spatial merge 2)")
        if not 0 <= self.history_frames <= 4:
            raise ConfigError(f"model.history_frames={self.history_frames}: expected 0..4")
        if self.heads_read_front and not (self.speed_head or self.hazard_head or self.scene_head):
            raise ConfigError("model.heads_read_front=true changes what the heads read, and no head is on: "
                              "set model.speed_head, model.hazard_head or model.scene_head")
        if not self.ego_motion and self.ego_past_waypoints:
            raise ConfigError("model.ego_past_waypoints=true shows the ego's motion that "
                              "model.ego_motion=false hides: set one of them the other way")
        if self.speed_residual and not self.speed_head:
            raise ConfigError("model.speed_residual=true changes the speed head's label, and it is off: "
                              "set model.speed_head=true")
        if self.speed_residual and not self.ego_motion:
            raise ConfigError("model.speed_residual=true adds the change to the ego's speed, which "
                              "model.ego_motion=false hides: set one of them the other way")
        if self.speed_max < 1:
            raise ConfigError(f"model.speed_max={self.speed_max}: must be >= 1 m/s")
        if self.max_cot_tokens < 1:
            raise ConfigError(f"model.max_cot_tokens={self.max_cot_tokens}: must be >= 1")
        if self.tiny_hidden % self.tiny_heads or (self.tiny_hidden // self.tiny_heads) % 16:
            raise ConfigError(f"model.tiny_hidden={self.tiny_hidden} / tiny_heads={self.tiny_heads}: "
                              "head size must be a multiple of 16 (3-D rope sections 1:1.5:1.5)")
        if self.tiny_vocab <= 256:
            raise ConfigError(f"model.tiny_vocab={self.tiny_vocab}: must exceed the 256 byte symbols")
        if self.tiny_heads % self.tiny_kv_heads:
            raise ConfigError(f"model.tiny_heads={self.tiny_heads} must be a multiple of "
                              f"tiny_kv_heads={self.tiny_kv_heads}")


@dataclass
class WorldSpec:
    """What the world model predicts (Sec. 3.2), as the target encoder defines it.

    features: F frames x T tokens of D-dim latent features (DINOv3), regressed from learnable
    queries with MSE. codes: F x T codebook indices (VQ-VAE, FSDrive-style), generated
    autoregressively as extra vocabulary. none: no world modelling.
    """

    mode: str = "features"
    frames: int = 5  # F: 1 (t+0) or 5 (t+0 .. t+2 s)
    tokens_per_frame: int = 17  # T
    dim: int | None = None  # D (features)
    codebook_size: int | None = None  # codes

    def __post_init__(self) -> None:
        if self.mode not in WORLD_MODES:
            raise ConfigError(f"world.mode={self.mode!r}: expected one of {WORLD_MODES}")
        if self.mode != "none" and (self.frames < 1 or self.tokens_per_frame < 1):
            raise ConfigError(f"world.frames={self.frames}, world.tokens_per_frame="
                              f"{self.tokens_per_frame}: both must be >= 1")
        if self.mode == "features" and not (self.dim and self.dim > 0):
            raise ConfigError("world.dim is required for mode='features' (the target encoder's "
                              "feature size)")
        if self.mode == "codes" and not (self.codebook_size and self.codebook_size > 1):
            raise ConfigError("world.codebook_size is required for mode='codes' (the VQ-VAE's "
                              "codebook size)")

    @classmethod
    def from_encoder(cls, encoder: Any | None, frames: int) -> WorldSpec:
        """The spec of a target encoder (deepsight.targets: `kind` "features" | "codes",
        `tokens_per_frame`, and `dim` or `codebook_size`); None (world=none) gives mode none."""
        if encoder is None:
            return cls(mode="none")
        if encoder.kind == "features":
            return cls("features", frames, int(encoder.tokens_per_frame), dim=int(encoder.dim))
        if encoder.kind == "codes":
            return cls("codes", frames, int(encoder.tokens_per_frame), codebook_size=int(encoder.codebook_size))
        raise ConfigError(f"target encoder kind {encoder.kind!r}: expected 'features' or 'codes'")

    @property
    def num_tokens(self) -> int:
        """World tokens in the sequence: F x T queries or codes, 0 for none."""
        return 0 if self.mode == "none" else self.frames * self.tokens_per_frame


@dataclass
class ActionTokenConfig:
    """Waypoints as tokens (Sec. 3.4).

    grid: one token per waypoint, the BEV cell that holds it (the paper's K cells);
    cells of `cell` metres over x in [x_min, x_max] (forward), y in [y_min, y_max] (right).
    pixel_offset: the released code's scheme, two tokens per waypoint, an x and a y offset
    from the ego in units of `offset_resolution` metres, `offset_values` values per axis.
    order: near_first (the waypoints in time order, the paper's) or far_first (the 2 s
    waypoint first, then 1.5 s, ...): decoding is autoregressive, so the first waypoint
    generated makes the decision the others follow, and at 0.5 s a brake differs from
    going on by about a cell while at 2 s it differs by metres.
    """

    scheme: str = "grid"
    waypoints: int = 4  # at 0.5 s steps: a 2 s horizon
    dt: float = 0.5
    x_min: float = -4.0
    x_max: float = 60.0
    y_min: float = -20.25  # an odd number of cells: one is centred on y = 0 (straight ahead)
    y_max: float = 20.25
    cell: float = 0.5
    offset_values: int = 511  # odd: offsets -(n//2) .. n//2
    offset_resolution: float = 0.25
    order: str = "near_first"

    def __post_init__(self) -> None:
        if self.scheme not in ACTION_SCHEMES:
            raise ConfigError(f"actions.scheme={self.scheme!r}: expected one of {ACTION_SCHEMES}")
        if self.order not in ACTION_ORDERS:
            raise ConfigError(f"actions.order={self.order!r}: expected one of {ACTION_ORDERS}")
        if self.waypoints < 1 or self.dt <= 0:
            raise ConfigError(f"actions.waypoints={self.waypoints}, actions.dt={self.dt}: must be > 0")
        if self.scheme == "grid":
            if self.cell <= 0 or self.x_max <= self.x_min or self.y_max <= self.y_min:
                raise ConfigError(f"actions grid x [{self.x_min}, {self.x_max}], y [{self.y_min}, "
                                  f"{self.y_max}], cell {self.cell}: empty or inverted")
            for name, span in (("x", self.x_max - self.x_min), ("y", self.y_max - self.y_min)):
                n = span / self.cell
                if abs(n - round(n)) > 1e-6:
                    raise ConfigError(f"actions: {name} range {span} m is not a whole number of "
                                      f"{self.cell} m cells")
        elif self.offset_values < 3 or self.offset_values % 2 == 0 or self.offset_resolution <= 0:
            raise ConfigError(f"actions.offset_values={self.offset_values} must be odd and >= 3, "
                              f"offset_resolution={self.offset_resolution} > 0")


@dataclass
class LossWeights:
    """Eq. 5: L = traj * CE(traj) + cot * CE(CoT) + world * L_world.

    `traj_sigma` > 0 (metres) trains each action token against a Gaussian over the cells
    around its target instead of the one-hot cell (not in the paper, which uses plain CE;
    0 keeps it). One-hot CE over K cells rewards only the exact cell, so a small model
    trained briefly gets no signal that a plan 1 m left of the label beats one 10 m off.

    `traj_first` weighs the first action token of each trajectory against the others
    (1 = a plain mean; not in the paper). Teacher-forced, the later waypoints see the
    labelled first one and only extend it, so the first generated token makes the
    decision (brake or go on) and, at weight 1, carries a quarter of the loss.

    `speed`, `hazard` and `scene` weigh the target-speed, hazard and scene heads' losses
    (`model.speed_head`, `model.hazard_head`, `model.scene_head`; no effect without them). `hazard_pos_weight` weighs each flag's
    positive samples in its BCE (BCEWithLogits' pos_weight, one per flag of
    `deepsight.data.scene_facts.HAZARDS`; 1 = plain BCE): the flags are rare (on the
    embedded val split about 13 % and 3 % positive), and at weight 1 a weak head learns to
    say "no" to the rarer one (balanced accuracy 0.5).
    """

    traj: float = 1.0
    cot: float = 1.0
    world: float = 1.0
    speed: float = 1.0
    hazard: float = 1.0
    scene: float = 1.0
    hazard_pos_weight: list[float] = field(default_factory=lambda: [1.0, 1.0])
    traj_sigma: float = 0.0
    traj_first: float = 1.0

    def __post_init__(self) -> None:
        if len(self.hazard_pos_weight) != 2 or not all(w > 0 for w in self.hazard_pos_weight):
            raise ConfigError(f"loss.hazard_pos_weight={list(self.hazard_pos_weight)}: must be two weights > 0 "
                              "(agent ahead, red light; 1 = plain BCE)")
        if self.traj_sigma < 0:
            raise ConfigError(f"loss.traj_sigma={self.traj_sigma}: must be >= 0 (metres; 0 = one-hot CE)")
        if not self.traj_first > 0:
            raise ConfigError(f"loss.traj_first={self.traj_first}: must be > 0 (1 = every trajectory token alike)")


@dataclass
class DeepSightConfig:
    """Everything the model, tokenizer and processor need."""

    model: ModelConfig = field(default_factory=ModelConfig)
    world: WorldSpec = field(default_factory=lambda: WorldSpec(mode="none"))
    actions: ActionTokenConfig = field(default_factory=ActionTokenConfig)
    loss: LossWeights = field(default_factory=LossWeights)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> DeepSightConfig:
        """From plain dicts or OmegaConf nodes: {model: {...}, world: {...}, actions, loss}.
        Missing groups take their defaults; unknown keys are an error that names them."""
        d = to_plain(d) or {}
        parts = {"model": ModelConfig, "world": WorldSpec, "actions": ActionTokenConfig,
                 "loss": LossWeights}
        unknown = set(d) - set(parts)
        if unknown:
            raise ConfigError(f"unknown config group(s) {sorted(unknown)}; expected {sorted(parts)}")
        return cls(**{k: from_dict(t, d.get(k), k) for k, t in parts.items() if k in d})


ConfigStore.instance().store(group="model", name="model_schema", node=schema_node(ModelConfig, exclude=("cot",)))


def prompt_text(cfg: DeepSightConfig) -> str:
    """`model.prompt` as the model reads it: its "4 waypoints" says the plan's real length
    (`actions.waypoints`, e.g. 6 for nuScenes). With 4 it is the text as written, so every
    4-waypoint run (and its golden tokens) is unchanged."""
    n = cfg.actions.waypoints
    return cfg.model.prompt if n == 4 else cfg.model.prompt.replace("4 waypoints", f"{n} waypoints")
