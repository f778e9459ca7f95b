"""DeepSight (Sec. 3): Qwen2.5-VL with learnable world queries, a world head and action tokens.

One forward pass prefills everything (Eq. 1): images (current views and history) through
the vision tower, the ego text, and the world queries Q_world [F, T, hidden] written into
the input embeddings at their placeholder positions (with model.ego_embedding, also an MLP
embedding of the ego numbers at <|ego_state|>: the tiny model's aid, off for the 3B). Causal attention puts Eq. 6's order
into the sequence: the CoT span and the trajectory tokens come after, and attend to, the
query positions. From the last hidden states:

- features mode: F = world_head(h at the queries) [B, F, T, D], L_world = MSE(F, F_gt) (Eq. 2);
- codes mode (the FSDrive-style VQ baseline): code tokens are vocabulary, teacher-forced
  in training and generated one by one at inference, L_world = CE over them;
- CoT and trajectory: LM cross-entropy over their tokens (Sec. 3.4);
- with model.speed_head (not in the paper): a linear head on h at the prompt's last token
  classifies the label plan's mean speed (two-hot over 1 m/s bins; with model.speed_residual
  its change from the ego's speed), L_speed = CE;
  with model.hazard_head, two logits there (an agent ahead in the lane, a red light),
  L_hazard = BCE against the annotations' flags; with model.scene_head, one logit per scene
  cue and one for the expert's braking decision (SCENE_FLAGS), L_scene = BCE.

The world switch (features, codes, none) acts through one object, `self.world`
(`deepsight.model.world_objective`): its prompt tokens, embedding writes, loss and
generated span; this module holds no branch on the mode.

L = lambda_traj L_traj + lambda_cot L_cot + lambda_world L_world (Eq. 5) (+ lambda_speed
L_speed + lambda_hazard L_hazard + lambda_scene L_scene), each term also returned alone. `predict` prefills once and decodes greedily with the KV cache, following
the grammar [codes] [CoT or placeholder] actions end (see `_grammar`).

Module paths inside the backbone: `vlm.model.visual` (the vision tower, frozen),
`vlm.model.language_model` (the LLM, trained), `vlm.lm_head`. The prefill is written out
(embed, scatter image embeddings and queries, 3-D rope positions from the ids, LLM) rather
than left to `vlm(input_ids=..., inputs_embeds=...)`, so that the cached-vision path and
the query writes are visible; a test checks both give the same losses.
"""

from __future__ import annotations

import time
from collections.abc import Generator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from transformers import (
    PreTrainedTokenizerBase,
    Qwen2_5_VLConfig,
    Qwen2_5_VLForConditionalGeneration,
)

from deepsight.conventions import SCENE_FLAGS
from deepsight.geometry import plan_speed
from deepsight.model.action_tokens import ActionTokenizer
from deepsight.model.config import DeepSightConfig, ModelConfig
from deepsight.model.processor import DeepSightProcessor, ModelBatch
from deepsight.model.text import ego_dim
from deepsight.model.tokenizer import TokenIds, build_tokenizer
from deepsight.model.world_objective import IGNORE, KIND_COT, KIND_TRAJ, world_objective

DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16, "float16": torch.float16}


# -- backbone configs -------------------------------------------------------------------
def _token_ids(ids: TokenIds) -> dict[str, int]:
    return {"image_token_id": ids.image_pad, "video_token_id": ids.video_pad,
            "vision_start_token_id": ids.vision_start, "vision_end_token_id": ids.vision_end}


def _mrope(head_dim: int) -> list[int]:
    """3-D rope sections (temporal, height, width) over head_dim/2 frequencies, in Qwen's
    16:24:24 proportion."""
    q = head_dim // 2
    return [q // 4, 3 * q // 8, q - q // 4 - 3 * q // 8]


def tiny_backbone_config(m: ModelConfig, ids: TokenIds) -> Qwen2_5_VLConfig:
    """A small Qwen2.5-VL with the real layout (3-D rope, window attention, 2x2 merger)."""
    vocab = -(-ids.vocab_size // 64) * 64
    d = m.tiny_vision_layers
    text = {"vocab_size": vocab, "hidden_size": m.tiny_hidden, "intermediate_size": m.tiny_intermediate,
            "num_hidden_layers": m.tiny_layers, "num_attention_heads": m.tiny_heads,
            "num_key_value_heads": m.tiny_kv_heads, "max_position_embeddings": 4096, "rms_norm_eps": 1e-6,
            "rope_parameters": {"rope_type": "default", "rope_theta": 1e6,
                                "mrope_section": _mrope(m.tiny_hidden // m.tiny_heads)},
            "bos_token_id": ids.eos, "eos_token_id": ids.eos, "pad_token_id": ids.pad}
    vision = {"depth": d, "hidden_size": m.tiny_vision_hidden, "intermediate_size": m.tiny_vision_intermediate,
              "num_heads": m.tiny_vision_heads, "out_hidden_size": m.tiny_hidden, "patch_size": 14,
              "spatial_merge_size": 2, "temporal_patch_size": 2, "window_size": 112,
              "fullatt_block_indexes": sorted({max(0, d // 2 - 1), d - 1})}
    return Qwen2_5_VLConfig(text_config=text, vision_config=vision, tie_word_embeddings=True, **_token_ids(ids))


def qwen2_5_vl_3b_config(ids: TokenIds, vocab_size: int = 151936) -> Qwen2_5_VLConfig:
    """Qwen2.5-VL-3B's architecture (paper Tables 9-10): vision 32 layers, hidden 1280,
    16 heads, patch 14; LLM 36 layers, hidden 2048, 16 heads of 128 with 2 KV heads."""
    text = {"vocab_size": max(vocab_size, -(-ids.vocab_size // 64) * 64), "hidden_size": 2048,
            "intermediate_size": 11008, "num_hidden_layers": 36, "num_attention_heads": 16,
            "num_key_value_heads": 2, "max_position_embeddings": 128000, "rms_norm_eps": 1e-6,
            "rope_parameters": {"rope_type": "default", "rope_theta": 1e6, "mrope_section": [16, 24, 24]},
            "bos_token_id": ids.eos, "eos_token_id": ids.eos, "pad_token_id": ids.pad}
    vision = {"depth": 32, "hidden_size": 1280, "intermediate_size": 3420, "num_heads": 16,
              "out_hidden_size": 2048, "patch_size": 14, "spatial_merge_size": 2, "temporal_patch_size": 2,
              "window_size": 112, "fullatt_block_indexes": [7, 15, 23, 31], "tokens_per_second": 2}
    return Qwen2_5_VLConfig(text_config=text, vision_config=vision, tie_word_embeddings=True, **_token_ids(ids))


def build_backbone(m: ModelConfig, ids: TokenIds) -> Qwen2_5_VLForConditionalGeneration:
    """The Qwen2.5-VL backbone: random tiny, random 3B, or 3B weights from a local folder."""
    dtype = DTYPES[m.dtype]
    if m.backbone == "qwen2_5_vl_3b" and m.pretrained:
        vlm = Qwen2_5_VLForConditionalGeneration.from_pretrained(
            m.pretrained, local_files_only=True, dtype=dtype, attn_implementation=m.attn_implementation)
        want = _token_ids(ids)
        got = {k: getattr(vlm.config, k) for k in want}
        if got != want:
            raise ValueError(f"model.pretrained={m.pretrained}: config vision token ids {got} differ from "
                             f"the tokenizer's {want}")
        rows = vlm.get_input_embeddings().num_embeddings
        if ids.vocab_size > rows:  # Qwen has spare rows: only ever grow, never shrink
            vlm.resize_token_embeddings(ids.vocab_size, pad_to_multiple_of=64)
        return vlm
    cfg = tiny_backbone_config(m, ids) if m.backbone == "tiny" else qwen2_5_vl_3b_config(ids)
    cfg._attn_implementation = m.attn_implementation
    vlm = Qwen2_5_VLForConditionalGeneration(cfg)
    if m.vision_seed is not None:
        with torch.random.fork_rng():
            torch.manual_seed(m.vision_seed)
            vlm.model.visual.apply(vlm._init_weights)
    return vlm.to(dtype)


def fourier_action_embeddings(actions: ActionTokenizer, hidden: int, std: float, seed: int = 0) -> torch.Tensor:
    """Action-token embeddings [K, hidden] with spatial structure: a fixed random projection
    of sin/cos features of where each token points, per axis, with periods from twice the
    range down to 4 cells.

    Not in the paper. A from-scratch model otherwise treats the K cells as unrelated
    classes and must learn each one; with neighbouring cells alike (and the LM head tied
    to the embeddings, so their logits alike too), what it learns for one cell carries to
    the cells around it. The features are separable in x and y, so the logits start as
    f(x) + g(y), whose argmax is a single cell.
    """
    c = actions.cfg

    def feats(u: torch.Tensor, cells: int) -> torch.Tensor:  # [K] in [0, 1] -> [K, 2 * octaves]
        octaves = int(np.log2(max(cells, 4) / 2)) + 1
        a = u[:, None] * torch.pi * 2.0 ** torch.arange(octaves)
        return torch.cat([a.sin(), a.cos()], 1)

    xy = torch.tensor(actions.coordinates(), dtype=torch.float32)
    if c.scheme == "grid":
        phi = torch.cat([feats((xy[:, 0] - c.x_min) / (c.x_max - c.x_min), actions.nx),
                         feats((xy[:, 1] - c.y_min) / (c.y_max - c.y_min), actions.ny)], 1)
    else:  # x-offset and y-offset tokens: the same 1-D features in separate blocks
        span = 2 * actions.half * c.offset_resolution
        f, is_y = feats(xy[:, 1] / span + 0.5, c.offset_values), xy[:, :1]
        phi = torch.cat([f * (1 - is_y), f * is_y], 1)
    proj = torch.randn(phi.shape[1], hidden, generator=torch.Generator().manual_seed(seed))
    e = phi @ proj
    return e * (std / e.std())


def init_action_embeddings(vlm: Qwen2_5_VLForConditionalGeneration, ids: TokenIds,
                           actions: ActionTokenizer) -> None:
    """Write `fourier_action_embeddings` into the input embeddings (and an untied LM head),
    at the scale of the other rows."""
    rows = slice(ids.action_first, ids.action_first + ids.action_count)
    with torch.no_grad():
        for w in {id(t): t for t in (vlm.get_input_embeddings().weight, vlm.lm_head.weight)}.values():
            std = float(w[: ids.action_first].float().std())
            w[rows] = fourier_action_embeddings(actions, w.shape[1], std).to(w.dtype)


def two_hot(v: torch.Tensor, bins: int) -> torch.Tensor:
    """Speeds [B] -> targets [B, bins + 1] over 1 m/s bins 0 .. bins: the two bins around
    each value, weighted so that the expected value is the speed (clamped to the range)."""
    v = v.clamp(0, bins)
    lo = v.floor().long().clamp(max=bins - 1)
    hi_w = v - lo
    out = torch.zeros(v.shape[0], bins + 1, device=v.device)
    out.scatter_(1, lo[:, None], (1 - hi_w)[:, None])
    out.scatter_add_(1, lo[:, None] + 1, hi_w[:, None])
    return out


# -- outputs ----------------------------------------------------------------------------
@dataclass
class DeepSightOutput:
    loss: torch.Tensor  # scalar, Eq. 5
    losses: dict[str, torch.Tensor]  # "traj", "cot" (cot on), "world" (world not none), unweighted
    traj_logits: torch.Tensor  # [B, A, K] logits over the action tokens at the action targets
    cot_logits: torch.Tensor | None  # [N_cot, V] logits at the CoT targets (batch order)
    world_pred: torch.Tensor | None  # [B, F, T, D] features mode
    code_logits: torch.Tensor | None  # [B, F*T, codebook] codes mode
    speed_logits: torch.Tensor | None = None  # [B, speed_max + 1], residual [B, 2 speed_max + 1] (model.speed_head)
    hazard_logits: torch.Tensor | None = None  # [B, 2] (model.hazard_head)
    scene_logits: torch.Tensor | None = None  # [B, len(SCENE_FLAGS)] (model.scene_head)


@dataclass
class Prediction:
    waypoints: np.ndarray  # [A, 2] metres, ego frame; the fallback when not ok
    ok: bool  # False: malformed generation (counted), waypoints = constant-velocity fallback
    reason: str | None  # why not ok
    cot: str | None  # the generated CoT text; None for the placeholder or cot off
    world: torch.Tensor | None  # [F, T, D] predicted latent features (features mode)
    codes: torch.Tensor | None  # [F, T] generated code indices, -1 where not a code (codes mode)
    tokens: list[int] = field(default_factory=list)  # every token after the prompt, forced ones too
    cot_truncated: bool = False  # the CoT hit max_cot_tokens and was closed by force
    speed: float | None = None  # m/s, the speed head's expected value (model.speed_head)
    speed_probs: list[float] | None = None  # the head's distribution over 0..speed_max m/s (readouts)
    hazards: list[float] | None = None  # the hazard head's probabilities (pos_weight undone), HAZARDS' order


@dataclass
class _Force:
    token: int


@dataclass
class _Choose:
    allowed: torch.Tensor | None  # [V] bool, None = any token


@dataclass
class _Decoding:
    """Greedy decoding state after the prefill."""

    cache: Any  # the KV cache
    attention_mask: torch.Tensor  # [B, P + steps]
    next_pos: torch.Tensor  # [B] rope position of the next token
    hidden: torch.Tensor  # [B, P, H] after the prefill, [B, 1, H] after a step
    prompt_ids: torch.Tensor  # [B, P] the left-padded prompts


@dataclass
class _Parsed:
    codes: list[int] = field(default_factory=list)
    cot: list[int] | None = None
    traj: list[int] = field(default_factory=list)
    error: str | None = None
    cot_truncated: bool = False


# -- the model --------------------------------------------------------------------------
class DeepSightModel(nn.Module):
    def __init__(self, cfg: DeepSightConfig, tokenizer: PreTrainedTokenizerBase,
                 vlm: Qwen2_5_VLForConditionalGeneration):
        super().__init__()
        self.cfg = cfg
        self.tokenizer = tokenizer
        self.ids = TokenIds.resolve(tokenizer, cfg)
        self.actions = ActionTokenizer(cfg.actions, self.ids.action_first, self.ids.traj_end)
        self.vlm = vlm
        rows = vlm.get_input_embeddings().num_embeddings
        if self.ids.vocab_size > rows:
            raise ValueError(f"tokenizer has {self.ids.vocab_size} tokens but the backbone only {rows} embedding "
                             "rows: build both with DeepSightModel.from_config")
        hidden = vlm.config.text_config.hidden_size
        self.world = world_objective(cfg.world)  # what world=... adds: tokens, loss, decoding
        self.world.attach(self, hidden, vlm.dtype)
        if cfg.model.ego_embedding:  # the ego numbers -> the <|ego_state|> token's embedding
            self.ego_mlp = nn.Sequential(nn.Linear(ego_dim(cfg.model.ego_far_route), hidden), nn.SiLU(),
                                         nn.Linear(hidden, hidden)).to(vlm.dtype)
        if cfg.model.freeze_vision:
            self.vlm.model.visual.requires_grad_(False)
            self.vlm.model.visual.eval()
        # model.heads_read_front: the first image's tokens, flattened, feed the heads
        self.front_tokens = (cfg.model.image_height // 28) * (cfg.model.image_width // 28)  # patch 14 x merge 2
        front = self.front_tokens * hidden if cfg.model.heads_read_front else 0
        if cfg.model.speed_head:
            bins = cfg.model.speed_max * (2 if cfg.model.speed_residual else 1) + 1  # speeds, or changes
            self.speed_head = nn.Linear(hidden + front, bins).to(vlm.dtype)
        if cfg.model.hazard_head:
            self.hazard_head = nn.Linear(front or hidden, 2).to(vlm.dtype)
            # loss.hazard_pos_weight, made once; not persistent: checkpoints keep the config, not it
            self.register_buffer("hazard_pos_weight", torch.tensor(cfg.loss.hazard_pos_weight), persistent=False)
        if cfg.model.scene_head:
            self.scene_head = nn.Linear(front or hidden, len(SCENE_FLAGS)).to(vlm.dtype)
        if cfg.model.gradient_checkpointing:  # recompute LLM layer activations in backward (3B)
            kwargs = {"use_reentrant": False}
            if hasattr(self.vlm, "activation_checkpointing_enable"):  # transformers >= 5.x's new name
                self.vlm.activation_checkpointing_enable(kwargs)
            else:
                self.vlm.gradient_checkpointing_enable(gradient_checkpointing_kwargs=kwargs)
        self._masks: dict[str, Any] = {}
        self._action_xy: torch.Tensor | None = None  # where each action token points (soft labels)

    @classmethod
    def from_config(cls, cfg: DeepSightConfig | Mapping[str, Any], tokenizer: PreTrainedTokenizerBase | None = None,
                    extra_texts: tuple[str, ...] | list[str] = ()) -> DeepSightModel:
        """Model (and, unless given, tokenizer) from the config records or their dict form."""
        cfg = cfg if isinstance(cfg, DeepSightConfig) else DeepSightConfig.from_dict(cfg)
        tokenizer = tokenizer if tokenizer is not None else build_tokenizer(cfg, extra_texts)
        ids = TokenIds.resolve(tokenizer, cfg)
        vlm = build_backbone(cfg.model, ids)
        if cfg.model.action_init == "fourier" and not cfg.model.pretrained:
            init_action_embeddings(vlm, ids, ActionTokenizer(cfg.actions, ids.action_first))
        return cls(cfg, tokenizer, vlm)

    def make_processor(self) -> DeepSightProcessor:
        return DeepSightProcessor(self.cfg, self.tokenizer)

    def train(self, mode: bool = True) -> DeepSightModel:
        super().train(mode)
        if self.cfg.model.freeze_vision:  # a frozen tower stays in eval mode
            self.vlm.model.visual.eval()
        return self

    def count_parameters(self) -> dict[str, int]:
        """Parameter counts: total, trainable, vision, llm (with embeddings), lm_head (when
        not tied to the embeddings), world (queries and head)."""
        def n(ps) -> int:
            return sum(p.numel() for p in ps)

        m = self.vlm.model
        tied = self.vlm.lm_head.weight is m.language_model.embed_tokens.weight
        world = [p for name, p in self.named_parameters() if name.startswith("world_")]
        return {"total": n(self.parameters()), "trainable": n(p for p in self.parameters() if p.requires_grad),
                "vision": n(m.visual.parameters()), "llm": n(m.language_model.parameters()),
                "lm_head": 0 if tied else n(self.vlm.lm_head.parameters()), "world": n(world)}

    # -- the prefill ------------------------------------------------------------------
    @property
    def vision_tower(self) -> nn.Module:
        """Qwen2.5-VL's vision tower (frozen or trained; what feature caches fingerprint)."""
        return self.vlm.model.visual

    def encode_images(self, pixel_values: torch.Tensor, image_grid_thw: torch.Tensor) -> torch.Tensor:
        """The vision tower: patches [N_patches, 1176] -> merged image embeddings
        [N_image_tokens, hidden], in batch order (what a feature cache stores)."""
        frozen = self.cfg.model.freeze_vision
        with torch.set_grad_enabled(torch.is_grad_enabled() and not frozen):
            visual = self.vision_tower
            return visual(pixel_values.to(visual.dtype), grid_thw=image_grid_thw).pooler_output

    def _embed(self, batch: ModelBatch, input_ids: torch.Tensor, image_embeds: torch.Tensor | None) -> torch.Tensor:
        """inputs_embeds [B, L, hidden]: token embeddings, image embeddings at <|image_pad|>,
        the world queries at <|world_query|>, the ego MLP's output at <|ego_state|>."""
        x = self.vlm.get_input_embeddings()(input_ids)
        if image_embeds is None:
            image_embeds = batch.image_embeds
        if image_embeds is None:
            image_embeds = self.encode_images(batch.pixel_values, batch.image_grid_thw)
        image_mask = (input_ids == self.ids.image_pad).unsqueeze(-1)
        if image_mask.sum() * x.shape[-1] != image_embeds.numel():
            raise ValueError(f"batch has {int(image_mask.sum())} image tokens but {image_embeds.shape[0]} "
                             "image embeddings")
        x = x.masked_scatter(image_mask, image_embeds.to(x.dtype))
        x = self.world.embed(self, x, input_ids)
        if self.cfg.model.ego_embedding:
            if batch.ego is None:
                raise ValueError("model.ego_embedding is on but the batch has no ego vectors: build it with "
                                 "this model's processor")
            e = self.ego_mlp(batch.ego.to(x.dtype))  # [B, H], one <|ego_state|> per row
            x = x.masked_scatter((input_ids == self.ids.ego_state).unsqueeze(-1), e)
        return x

    def _positions(self, input_ids: torch.Tensor, mm_types: torch.Tensor, grid: torch.Tensor,
                   attention_mask: torch.Tensor) -> torch.Tensor:
        """3-D rope positions [3, B, L]: (t, h, w) grids over image tokens, 1-D elsewhere."""
        pos, _ = self.vlm.model.get_rope_index(input_ids, mm_token_type_ids=mm_types, image_grid_thw=grid,
                                               attention_mask=attention_mask)
        return pos

    def _llm(self, x: torch.Tensor, pos: torch.Tensor, attention_mask: torch.Tensor, cache=None,
             use_cache: bool = False):
        return self.vlm.model.language_model(inputs_embeds=x, position_ids=pos, attention_mask=attention_mask,
                                             cache=cache, use_cache=use_cache)

    # -- training forward -------------------------------------------------------------
    def forward(self, batch: ModelBatch, image_embeds: torch.Tensor | None = None) -> DeepSightOutput:
        """Teacher-forced pass over a batch with targets. `image_embeds` (or
        batch.image_embeds) replaces the vision tower with its cached output."""
        if batch.labels is None:
            raise ValueError("forward needs a batch with targets (processor(samples, targets=True))")
        x = self._embed(batch, batch.input_ids, image_embeds)
        pos = self._positions(batch.input_ids, batch.mm_token_type_ids, batch.image_grid_thw, batch.attention_mask)
        h = self._llm(x, pos, batch.attention_mask).last_hidden_state  # [B, L, H]
        B = batch.batch_size

        # position i predicts token i+1: logits only where the next token is a target
        target, kind = batch.labels[:, 1:], batch.label_kind[:, 1:]
        sel = target != IGNORE
        logits = self.vlm.lm_head(h[:, :-1][sel]).float()  # [N_targets, V]
        ce = F.cross_entropy(logits, target[sel], reduction="none")
        kind = kind[sel]
        a0, na = self.ids.action_first, self.ids.action_count
        is_action = (target[sel] >= a0) & (target[sel] < a0 + na)
        if self.cfg.loss.traj_sigma > 0:  # action tokens against a Gaussian over nearby cells
            q = self._soft_action_targets(target[sel][is_action] - a0)  # [N_act, K]
            ce = ce.clone()
            ce[is_action] = -(q * logits[is_action].log_softmax(-1)[:, a0: a0 + na]).sum(-1)
        traj = kind == KIND_TRAJ
        if self.cfg.loss.traj_first == 1.0:
            losses = {"traj": ce[traj].mean()}
        else:  # a weighted mean: each sample's first action token weighs traj_first
            w = torch.ones_like(ce)
            first = torch.nonzero(is_action).view(B, -1)[:, 0]  # [B] index of each sample's first action target
            w[first] = self.cfg.loss.traj_first
            losses = {"traj": (w * ce)[traj].sum() / w[traj].sum()}
        if self.cfg.model.cot:
            losses["cot"] = ce[kind == KIND_COT].mean()

        traj_logits = logits[is_action].view(B, -1, logits.shape[-1])[..., a0: a0 + na]  # [B, A, K]
        cot_logits = logits[kind == KIND_COT] if self.cfg.model.cot else None
        world_loss, world_pred, code_logits = self.world.loss(self, h, batch.query_mask, batch.world_target,
                                                              logits, ce, kind)
        if world_loss is not None:
            losses["world"] = world_loss
        speed_logits = hazard_logits = scene_logits = None
        L = batch.input_ids.shape[1]
        last = L - batch.attention_mask.sum(1) + batch.prompt_lengths - 1  # [B] the prompt's last token
        h_last = h[torch.arange(B, device=h.device), last]  # [B, H]: where the heads read
        speed_in, flags_in = self._head_inputs(h, batch.input_ids, h_last)
        if self.cfg.model.speed_head:
            if batch.waypoints is None:
                raise ValueError("model.speed_head needs the batch's label waypoints (processor(samples, targets=True))")
            speed_logits = self.speed_head(speed_in).float()  # [B, S]
            q = self._speed_target(plan_speed(batch.waypoints.float(), self.cfg.actions.dt), batch.speed)
            losses["speed"] = -(q * speed_logits.log_softmax(-1)).sum(-1).mean()
        if self.cfg.model.hazard_head:
            if batch.hazards is None:
                raise ValueError("model.hazard_head needs the batch's hazard flags (samples built with hazards=True)")
            hazard_logits = self.hazard_head(flags_in).float()
            losses["hazard"] = F.binary_cross_entropy_with_logits(hazard_logits, batch.hazards.float(),
                                                                  pos_weight=self.hazard_pos_weight.float())
        if self.cfg.model.scene_head:
            if batch.scene is None:
                raise ValueError("model.scene_head needs the batch's scene flags (samples built with scene=True)")
            scene_logits = self.scene_head(flags_in).float()
            losses["scene"] = F.binary_cross_entropy_with_logits(scene_logits, batch.scene.float())
        lw = self.cfg.loss
        weight = {"traj": lw.traj, "cot": lw.cot, "world": lw.world, "speed": lw.speed, "hazard": lw.hazard,
                  "scene": lw.scene}
        loss = sum(weight[k] * v for k, v in losses.items())
        return DeepSightOutput(loss, losses, traj_logits, cot_logits, world_pred, code_logits, speed_logits,
                               hazard_logits, scene_logits)

    def _head_inputs(self, h: torch.Tensor, input_ids: torch.Tensor,
                     h_last: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """What the speed head and the flag heads read: h_last [B, H] for both, or with
        model.heads_read_front [B, H + T*H] and [B, T*H], the first image's T tokens' last
        hidden states flattened in their raster order (h [B, L, H] over ids [B, L])."""
        if not self.cfg.model.heads_read_front:
            return h_last, h_last
        B, T = h.shape[0], self.front_tokens
        image = input_ids == self.ids.image_pad  # [B, L]
        first = image & (image.cumsum(1) <= T)  # every row holds T of them: the processor's layout
        front = h[first].view(B, T * h.shape[-1])
        return torch.cat([h_last, front], -1), front

    def _speed_target(self, label: torch.Tensor, ego: torch.Tensor) -> torch.Tensor:
        """The speed head's two-hot target [B, bins] for label speeds [B] at ego speeds [B]:
        over the speeds 0 .. speed_max, or with model.speed_residual over the changes
        -speed_max .. speed_max (bin i is the change i - speed_max)."""
        M = self.cfg.model.speed_max
        if not self.cfg.model.speed_residual:
            return two_hot(label, M)
        return two_hot(label - ego.to(label) + M, 2 * M)

    def _speed(self, x: torch.Tensor, ego: torch.Tensor) -> list[tuple[float, list[float]] | None]:
        """The speed head's expected value (m/s) and its distribution over the whole m/s bins
        0 .. speed_max, from its inputs [B, *] (`_head_inputs`) at the ego speeds [B]. With
        model.speed_residual each change bin d moves to the speed ego + d (clamped to the
        range, split between the two bins around it), so both read as absolute speeds."""
        if not self.cfg.model.speed_head:
            return [None] * x.shape[0]
        p = self.speed_head(x).float().softmax(-1)  # [B, S]
        if self.cfg.model.speed_residual:
            M = self.cfg.model.speed_max
            d = torch.arange(-M, M + 1, dtype=p.dtype, device=p.device)  # [2M+1] the changes
            v = ego.to(p)[:, None] + d  # [B, 2M+1] the speeds they lead to
            p = torch.einsum("bk,bks->bs", p, two_hot(v.flatten(), M).view(*v.shape, M + 1))  # [B, M+1]
        v = p @ torch.arange(p.shape[1], dtype=p.dtype, device=p.device)
        return [(float(x), row) for x, row in zip(v, p.tolist(), strict=True)]

    def _hazards(self, x: torch.Tensor) -> list[list[float] | None]:
        """The hazard head's probabilities [B][2] from its inputs [B, *] (`_head_inputs`),
        corrected for `loss.hazard_pos_weight`: BCE with positives weighed w is minimised by
        the logit of the odds times w, so log w comes off each logit before the sigmoid."""
        if not self.cfg.model.hazard_head:
            return [None] * x.shape[0]
        logits = self.hazard_head(x).float() - self.hazard_pos_weight.float().log()
        return logits.sigmoid().tolist()

    def _soft_action_targets(self, index: torch.Tensor) -> torch.Tensor:
        """Soft labels [N, K] for action-token indices [N] (0-based in the action block):
        exp(-d^2 / 2 sigma^2) over the tokens' metric distance d to the target, normalised;
        pixel_offset tokens only weigh tokens of the same axis."""
        xy = self._action_xy  # built once per device
        if xy is None or xy.device != index.device:
            xy = torch.as_tensor(self.actions.coordinates(), dtype=torch.float32, device=index.device)  # [K, 2]
            self._action_xy = xy
        if self.actions.cfg.scheme == "grid":
            d2 = torch.cdist(xy[index], xy).square()
        else:  # column 0: the axis (0 = x, 1 = y), column 1: the offset in metres
            d2 = (xy[index, 1:] - xy[None, :, 1]).square()
            d2 = d2.masked_fill(xy[index, :1] != xy[None, :, 0], float("inf"))
        return torch.softmax(-d2 / (2 * self.cfg.loss.traj_sigma ** 2), dim=-1)

    # -- inference --------------------------------------------------------------------
    def _grammar(self, constrained: bool, force_cot: bool | None = None) -> Generator[_Force | _Choose, int, _Parsed]:
        """What each generated token may be, as a generator: it yields a request (force a
        token, or choose the argmax among `allowed`), receives the token, and returns the
        parsed spans. Unconstrained, every choice is free and malformed spans are caught
        when parsed. `force_cot` True / False forces the CoT open / its placeholder (the
        latency benchmark's "CoT always / never"); None lets the model decide."""
        ids, m, out = self.ids, self.cfg.model, _Parsed()
        masks = self._grammar_masks()

        def choose(name: str) -> _Choose:
            return _Choose(masks[name] if constrained else None)

        out.codes = yield from self.world.grammar(ids, choose, _Force)  # the codes world's span first
        if m.cot:
            if force_cot is None:
                t = yield choose("cot_open")
            else:
                t = yield _Force(ids.think_start if force_cot else ids.cot_none)
            if t == ids.think_start:
                out.cot = []
                for _ in range(m.max_cot_tokens):
                    t = yield choose("cot_body")
                    if t == ids.think_end:
                        break
                    out.cot.append(t)
                else:
                    out.cot_truncated = True
                    yield _Force(ids.think_end)
            elif t != ids.cot_none:
                out.error = f"CoT span must open with <think> or <|cot_none|>, got token {t}"
        if m.cot or self.world.generates:  # otherwise <|traj_start|> ends the prompt
            yield _Force(ids.traj_start)
        for i in range(self.actions.tokens_per_trajectory):
            out.traj.append((yield choose(f"action_{i % self.actions.per_waypoint}")))
        out.traj.append((yield _Choose(None)))  # the end token is the model's own: never forced
        return out

    def _grammar_masks(self) -> dict[str, torch.Tensor]:
        """[V] bool masks of the tokens each constrained choice allows (built once per device)."""
        dev = self.vlm.lm_head.weight.device
        if self._masks.get("device") != dev:
            V, ids = self.vlm.get_input_embeddings().num_embeddings, self.ids

            def mask(allowed) -> torch.Tensor:
                m = torch.zeros(V, dtype=torch.bool, device=dev)
                m[torch.as_tensor(list(allowed), dtype=torch.long, device=dev)] = True
                return m

            special = set(self.tokenizer.added_tokens_decoder) | set(self.tokenizer.all_special_ids)
            text = [i for i in range(ids.vocab_size) if i not in special]
            # CoT text: ordinary tokens only (no markers, action or vision tokens), or its end
            self._masks = {"device": dev, "cot_open": mask([ids.think_start, ids.cot_none]),
                           "cot_body": mask(text + [ids.think_end])}
            for i in range(self.actions.per_waypoint):
                self._masks[f"action_{i}"] = mask(self.actions.allowed_ids(i))
            self._masks.update({k: mask(v) for k, v in self.world.masks(ids).items()})
        return self._masks

    def _prompt(self, batch: ModelBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Each row's prompt (its real tokens up to prompt_lengths), left-padded again:
        input_ids, mm types, attention mask, all [B, P]."""
        lengths = batch.attention_mask.sum(1)
        L, P = batch.input_ids.shape[1], int(batch.prompt_lengths.max())
        ids = torch.full((batch.batch_size, P), self.ids.pad, dtype=torch.long, device=batch.input_ids.device)
        mm, att = torch.zeros_like(ids, dtype=batch.mm_token_type_ids.dtype), torch.zeros_like(ids)
        for b in range(batch.batch_size):
            start, n = L - int(lengths[b]), int(batch.prompt_lengths[b])
            ids[b, P - n:] = batch.input_ids[b, start: start + n]
            mm[b, P - n:] = batch.mm_token_type_ids[b, start: start + n]
            att[b, P - n:] = 1
        return ids, mm, att

    def _prefill(self, batch: ModelBatch, image_embeds: torch.Tensor | None = None) -> _Decoding:
        """One pass over every row's prompt (left-padded), keeping the KV cache."""
        ids, mm, att = self._prompt(batch)
        x = self._embed(batch, ids, image_embeds)
        pos = self._positions(ids, mm, batch.image_grid_thw, att)  # [3, B, P]
        out = self._llm(x, pos, att, use_cache=True)
        # generated tokens are text: one position each, after the prompt's largest
        return _Decoding(out.cache, att, pos.amax(dim=(0, 2)) + 1, out.last_hidden_state, ids)

    def _step(self, d: _Decoding, tokens: torch.Tensor) -> None:
        """Feed k tokens per row [B, k] (or one, [B]) through the cache; d.hidden becomes
        [B, k, H]."""
        tokens = tokens[:, None] if tokens.dim() == 1 else tokens
        B, k = tokens.shape
        d.attention_mask = torch.cat([d.attention_mask, torch.ones_like(d.attention_mask[:, :1]).expand(B, k)], dim=1)
        pos = (d.next_pos.view(B, 1) + torch.arange(k, device=tokens.device)).view(1, B, k).expand(3, B, k)
        out = self._llm(self.vlm.get_input_embeddings()(tokens), pos, d.attention_mask, cache=d.cache,
                        use_cache=True)
        d.cache, d.hidden, d.next_pos = out.cache, out.last_hidden_state, d.next_pos + k

    @torch.no_grad()
    def predict(self, batch: ModelBatch, constrained: bool = True,
                image_embeds: torch.Tensor | None = None, timing: dict[str, float] | None = None,
                force_cot: bool | None = None, subcell: int = 0) -> list[Prediction]:
        """Prefill each sample's prompt once, read the world features at the queries, then
        decode greedily with the KV cache: codes (codes mode), the CoT or its placeholder
        (cot on), the action tokens and the end token. Works on training batches (their
        targets are ignored) and on processor(samples, targets=False) batches. `timing`,
        when given, receives the seconds spent in prefill (vision tower included when the
        batch has pixels) and decode, and the decode steps. `force_cot`: see `_grammar`.
        `subcell` > 0: each waypoint is the probability-weighted mean of the cells within
        that many cells of the greedy token (`ActionTokenizer.refine`); the tokens fed back
        stay the greedy ones, so the plan's decisions are unchanged."""
        B = batch.batch_size
        t0 = time.perf_counter()
        d = self._prefill(batch, image_embeds)
        t1 = time.perf_counter()
        steps = 0
        world = self.world.read(self, d.hidden, d.prompt_ids)  # [B, F, T, D] (features) or None
        # left-padded prompts: the last column is each one's end
        speed_in, flags_in = self._head_inputs(d.hidden, d.prompt_ids, d.hidden[:, -1])
        speeds, hazards = self._speed(speed_in, batch.speed), self._hazards(flags_in)
        grammars = [self._grammar(constrained, force_cot) for _ in range(B)]
        requests: list[Any] = [next(g) for g in grammars]
        parsed: list[_Parsed | None] = [None] * B
        tokens: list[list[int]] = [[] for _ in range(B)]
        action_probs: list[list[np.ndarray]] = [[] for _ in range(B)]
        a0, na = self.ids.action_first, self.ids.action_count
        while True:
            logits = self.vlm.lm_head(d.hidden[:, -1]).float()  # [B, V]
            step = torch.full((B,), self.ids.pad, dtype=torch.long, device=logits.device)
            for b, req in enumerate(requests):
                if req is None:  # finished: feed padding, ignore its outputs
                    continue
                if isinstance(req, _Force):
                    t = req.token
                else:
                    lb = logits[b] if req.allowed is None else logits[b].masked_fill(~req.allowed, float("-inf"))
                    t = int(lb.argmax())
                    if subcell and self.actions.is_action(t):
                        action_probs[b].append(torch.softmax(lb, -1)[a0: a0 + na].cpu().numpy())
                step[b] = t
                tokens[b].append(t)
                try:
                    requests[b] = grammars[b].send(t)
                except StopIteration as stop:
                    requests[b], parsed[b] = None, stop.value
            # tokens the grammar forces next need no logits: feed them in the same step
            cols = [step]
            while (any(r is not None for r in requests)
                   and all(r is None or isinstance(r, _Force) for r in requests)):
                col = torch.full_like(step, self.ids.pad)
                for b, req in enumerate(requests):
                    if req is None:
                        continue
                    col[b] = req.token
                    tokens[b].append(req.token)
                    try:
                        requests[b] = grammars[b].send(req.token)
                    except StopIteration as stop:
                        requests[b], parsed[b] = None, stop.value
                cols.append(col)
            if all(r is None for r in requests):
                break
            self._step(d, torch.stack(cols, 1))
            steps += 1
        if timing is not None:
            timing.update(prefill=t1 - t0, decode=time.perf_counter() - t1, decode_steps=float(steps))
        preds = [self._finish(parsed[b], tokens[b], float(batch.speed[b]), None if world is None else world[b],
                              action_probs[b] if subcell else None, subcell)
                 for b in range(B)]
        for p, v, hz in zip(preds, speeds, hazards, strict=True):
            if v is not None:
                p.speed, p.speed_probs = v
            p.hazards = hz
        return preds

    def _finish(self, p: _Parsed, tokens: list[int], speed: float, world: torch.Tensor | None,
                action_probs: list[np.ndarray] | None = None, subcell: int = 0) -> Prediction:
        """Parsed spans -> Prediction; any malformed span is a failure with the fallback."""
        ids = self.ids
        codes, world_error = self.world.finish(ids, p.codes)
        error = p.error or world_error
        # a broken codes/CoT span fails the whole generation, like a broken trajectory
        dec = self.actions.fail(speed, error) if error else self.actions.decode(p.traj, speed, ids.vocab_size)
        if dec.ok and subcell:  # the span's own tokens are the last action tokens chosen
            probs = (action_probs or [])[-self.actions.tokens_per_trajectory:]
            dec.waypoints = self.actions.refine(p.traj, probs, subcell).astype(np.float32)
        cot = self.tokenizer.decode(p.cot) if p.cot is not None else None
        return Prediction(dec.waypoints, dec.ok, dec.reason, cot, None if world is None else world.float().cpu(),
                          codes, tokens, p.cot_truncated)
