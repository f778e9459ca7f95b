"""Training samples (docs/data_format.md "Training samples") -> one model batch.

One sequence per sample, all of it prefilled in one pass (Eq. 1), in Eq. 6's order:

    prompt  " cameras:" [<|vision_start|> <|image_pad|>*n <|vision_end|>] x V
            " history:" [the same] x history_frames       (front camera, t-1 .. t-4)
            ego text ([speed, acceleration,] target point, command) [<|ego_state|>]
    world   features: <|world_start|> <|world_query|> x F*T <|world_end|>
            codes:    <|code_start|> | <|code_k|> x F*T <|code_end|>
    CoT     (cot on)  | <think> summary </think>   or   | <|cot_none|>   (cot None)
    traj    <|traj_start|> | a_1 .. a_A <|traj_end|>

`<|ego_state|>` (model.ego_embedding) is where the model writes an MLP embedding of the
ego text's numbers. `|` marks where generation starts (`ModelBatch.prompt_lengths`): the
first code token in codes mode, else the CoT span, else the first action token. Labels
are -100 except the code tokens (world CE), the CoT span and the action tokens with the end
token; markers that the grammar forces are neither labelled nor generated. `label_kind` says which loss each
target feeds. Sequences are left-padded, in training and generation alike.

Images are resized to (image_height, image_width) and cut into Qwen2.5-VL's patch layout
(14 px patches, the frame repeated over the temporal patch of 2, rows ordered by 2 x 2
merge groups), normalised with the CLIP mean/std Qwen uses.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from transformers import PreTrainedTokenizerBase

from deepsight.model.action_tokens import ActionTokenizer
from deepsight.model.config import DeepSightConfig, prompt_text
from deepsight.model.text import ego_text, ego_vector
from deepsight.model.tokenizer import TokenIds
from deepsight.model.world_objective import (
    IGNORE,
    KIND_CODE,
    KIND_COT,
    KIND_NONE,
    KIND_TRAJ,
    world_objective,
)

PATCH, MERGE, TEMPORAL = 14, 2, 2  # Qwen2.5-VL's vision tower
CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)


class SampleError(ValueError):
    """A training sample that does not match docs/data_format.md; names the sample and key."""


@dataclass
class ModelBatch:
    """A collated batch. Row b's real tokens are the last attention_mask[b].sum() ones."""

    input_ids: torch.Tensor  # [B, L] long, left-padded
    attention_mask: torch.Tensor  # [B, L] long, 1 = token
    mm_token_type_ids: torch.Tensor  # [B, L] int, 1 at <|image_pad|> (3-D rope), else 0
    query_mask: torch.Tensor  # [B, L] bool, the world-query placeholders
    prompt_lengths: torch.Tensor  # [B] long, real tokens before the first generated one
    image_grid_thw: torch.Tensor  # [N_images, 3] long, (1, H/14, W/14), batch order
    vision_tokens: list[int]  # merged vision tokens per sample (to split cached embeds)
    speed: torch.Tensor  # [B] float, m/s (the decode fallback needs it)
    ego: torch.Tensor | None = None  # [B, EGO_DIM] float: ego_vector (model.ego_embedding)
    pixel_values: torch.Tensor | None = None  # [N_patches, 3*2*14*14] float
    image_embeds: torch.Tensor | None = None  # [sum(vision_tokens), hidden]: cached tower output
    labels: torch.Tensor | None = None  # [B, L] long, the token at target positions, else -100
    label_kind: torch.Tensor | None = None  # [B, L] long, KIND_* per target
    world_target: torch.Tensor | None = None  # [B, F, T, D] float or [B, F, T] long
    waypoints: torch.Tensor | None = None  # [B, A, 2] float, ego frame metres
    hazards: torch.Tensor | None = None  # [B, 2] float in {0, 1} (model.hazard_head)
    scene: torch.Tensor | None = None  # [B, len(SCENE_FLAGS)] float in {0, 1} (model.scene_head)
    clipped_waypoints: int = 0  # target waypoints outside the action grid (clipped)
    cot_truncated: int = 0  # CoT texts cut at max_cot_tokens
    meta: list[dict[str, Any]] | None = None  # clip, frame (and future_boxes on validation) per sample

    @property
    def batch_size(self) -> int:
        return self.input_ids.shape[0]

    def _map(self, fn) -> ModelBatch:
        return ModelBatch(**{f.name: fn(getattr(self, f.name)) if isinstance(getattr(self, f.name), torch.Tensor)
                             else getattr(self, f.name) for f in fields(self)})

    def to(self, device: torch.device | str, non_blocking: bool = False) -> ModelBatch:
        """All tensors on `device` (Lightning's batch transfer calls this)."""
        return self._map(lambda t: t.to(device, non_blocking=non_blocking))

    def pin_memory(self) -> ModelBatch:  # DataLoader(pin_memory=True) calls this
        return self._map(lambda t: t.pin_memory())


# The flag heads (BCE on annotated flags): name -> (the ModelConfig switch, the sample key
# and ModelBatch field of its targets); DeepSightOutput holds its logits as `<name>_logits`.
FLAG_HEADS = {"hazard": ("hazard_head", "hazards"), "scene": ("scene_head", "scene")}


def patchify(image: torch.Tensor) -> torch.Tensor:
    """A normalised image [3, H, W] -> Qwen2.5-VL patches [H/14 * W/14, 3*2*14*14].

    The frame fills both temporal slots; rows run over 2 x 2 merge groups (row-major),
    then the 4 patches inside a group, as the vision tower's window attention and patch
    merger expect (the order of transformers' Qwen2VLImageProcessor).
    """
    c, h, w = image.shape
    gh, gw = h // PATCH, w // PATCH
    x = image.unsqueeze(0).expand(TEMPORAL, c, h, w)  # [2, 3, H, W]
    x = x.reshape(TEMPORAL, c, gh // MERGE, MERGE, PATCH, gw // MERGE, MERGE, PATCH)
    x = x.permute(2, 5, 3, 6, 1, 0, 4, 7)  # [gh/2, gw/2, 2, 2, C, T, 14, 14]
    return x.reshape(gh * gw, c * TEMPORAL * PATCH * PATCH)


class DeepSightProcessor:
    """`processor(samples) -> ModelBatch`: a collate function for a torch DataLoader.

    `targets=False` builds generation-only batches (closed loop: no waypoints, CoT or world
    targets needed). A sample may carry `image_embeds` [its vision tokens, hidden] (the
    cached frozen-tower output); then all samples must, and no pixels are prepared.
    """

    def __init__(self, cfg: DeepSightConfig, tokenizer: PreTrainedTokenizerBase):
        self.cfg = cfg
        self.tok = tokenizer
        self.ids = TokenIds.resolve(tokenizer, cfg)
        self.actions = ActionTokenizer(cfg.actions, self.ids.action_first, self.ids.traj_end)
        self.world = world_objective(cfg.world)
        m = cfg.model
        self.tokens_per_image = (m.image_height // (PATCH * MERGE)) * (m.image_width // (PATCH * MERGE))
        self.prompt = prompt_text(cfg)
        self._text = {s: self._encode(s) for s in (self.prompt, " cameras:", " history:")}
        self._mean = torch.tensor(CLIP_MEAN).view(3, 1, 1)
        self._std = torch.tensor(CLIP_STD).view(3, 1, 1)

    def _encode(self, text: str) -> list[int]:
        return self.tok(text, add_special_tokens=False)["input_ids"]

    # -- one sample -------------------------------------------------------------------
    def _sequence(self, s: dict[str, Any], targets: bool) -> dict[str, Any]:
        """Token ids, modality types, labels and bookkeeping of one sample."""
        m, ids = self.cfg.model, self.ids
        name = f"sample {s.get('clip', '?')}:{s.get('frame', '?')}"
        seq: list[tuple[list[int], int, int, bool]] = []  # (ids, mm type, label kind, labelled)

        def add(tokens: list[int], mm: int = 0, kind: int = KIND_NONE, labelled: bool = False) -> None:
            seq.append((tokens, mm, kind, labelled))

        n_img = self._num_images(s, name)
        add(self._text[self.prompt] + self._text[" cameras:"])
        for i in range(n_img):
            if i == n_img - m.history_frames:
                add(self._text[" history:"])
            add([ids.vision_start])
            add([ids.image_pad] * self.tokens_per_image, mm=1)
            add([ids.vision_end])
        motion = (_scalar(s, "speed", name), _get(s, "acceleration", name, (2,))) if m.ego_motion else (None, None)
        values = (*motion, _get(s, "target_point", name, (2,)), int(_scalar(s, "command", name)))
        far = (_get(s, "far_point", name, (2,)), int(_scalar(s, "command_far", name))) if m.ego_far_route else None
        try:
            ego = ego_text(*values, m.text_decimals,
                           _get(s, "past_waypoints", name, (4, 2)) if m.ego_past_waypoints else None, far)
        except ValueError as e:
            raise SampleError(f"{name}: {e}") from e
        add(self._encode(ego) + ([ids.ego_state] if m.ego_embedding else []))
        prompt_len = None  # set where generation starts
        world_target = self._world_target(s, name) if targets and self.world.has_target else None
        add(self.world.prompt_tokens(ids))
        if self.world.generates:
            prompt_len = _count(seq)
        if targets:
            for tokens, kind, labelled in self.world.target_segments(ids, world_target):
                add(tokens, kind=kind, labelled=labelled)
        truncated = clipped = 0
        if m.cot:
            prompt_len = prompt_len if prompt_len is not None else _count(seq)
            if targets:
                if "cot" not in s:
                    raise SampleError(f"{name}: key 'cot' missing (model.cot is on; None means simple)")
                cot = s["cot"]
                if cot is None:
                    add([ids.cot_none], kind=KIND_COT, labelled=True)
                else:
                    if not isinstance(cot, str):
                        raise SampleError(f"{name}: key 'cot' must be str or None, got {type(cot).__name__}")
                    body = self._encode(cot)
                    truncated = int(len(body) > m.max_cot_tokens)
                    add([ids.think_start] + body[: m.max_cot_tokens] + [ids.think_end], kind=KIND_COT,
                        labelled=True)
        add([ids.traj_start])
        prompt_len = prompt_len if prompt_len is not None else _count(seq)
        if targets:
            enc = self.actions.encode(_get(s, "waypoints", name, (self.cfg.actions.waypoints, 2)))
            clipped = enc.clipped
            add(enc.ids + [ids.traj_end], kind=KIND_TRAJ, labelled=True)
        else:
            seq = _cut(seq, prompt_len)
        input_ids = [t for toks, *_ in seq for t in toks]
        return {
            "input_ids": input_ids,
            "mm": [mm for toks, mm, *_ in seq for _ in toks],
            "labels": [t if lab else IGNORE for toks, _, _, lab in seq for t in toks],
            "kind": [k if lab else KIND_NONE for toks, _, k, lab in seq for _ in toks],
            "prompt_len": prompt_len,
            "n_img": n_img,
            "truncated": truncated,
            "clipped": clipped,
            "budget": _budget(seq, ids),
            "world_target": world_target,
            "ego": ego_vector(*values, far) if m.ego_embedding else None,
        }

    def _num_images(self, s: dict[str, Any], name: str) -> int:
        if "image_embeds" in s and "images" not in s:  # cached: count from the embeds
            n = int(s["image_embeds"].shape[0])
            if n % self.tokens_per_image:
                raise SampleError(f"{name}: key 'image_embeds' has {n} rows, not a multiple of "
                                  f"{self.tokens_per_image} tokens per image")
            return n // self.tokens_per_image
        imgs = _images(s, "images", name)
        hist = _images(s, "history", name) if self.cfg.model.history_frames else None
        if hist is not None and hist.shape[0] < self.cfg.model.history_frames:
            raise SampleError(f"{name}: key 'history' has {hist.shape[0]} frames, "
                              f"model.history_frames={self.cfg.model.history_frames}")
        return imgs.shape[0] + self.cfg.model.history_frames

    def _world_target(self, s: dict[str, Any], name: str) -> torch.Tensor:
        """The sample's `world_target`, checked by the world objective."""
        if "world_target" not in s:
            raise SampleError(f"{name}: key 'world_target' missing (world.mode={self.world.mode})")
        error = self.world.target_error(s["world_target"])
        if error is not None:
            raise SampleError(f"{name}: {error}")
        return self.world.target_tensor(s["world_target"])

    def _pixels(self, s: dict[str, Any], name: str) -> torch.Tensor:
        """All images of a sample (cameras, then history) -> patches [n * H/14 * W/14, 1176]."""
        m = self.cfg.model
        imgs = [_images(s, "images", name)]
        if m.history_frames:
            imgs.append(_images(s, "history", name)[: m.history_frames])
        return torch.cat([self.image_patches(i)[0] for i in imgs])  # groups may differ in size

    def image_patches(self, images: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """uint8 [n, h, w, 3] -> (patches [n * H/14 * W/14, 1176], image_grid_thw [n, 3]):
        what `DeepSightModel.encode_images` takes (a vision-feature cache uses it too)."""
        x = self._resize(torch.as_tensor(np.ascontiguousarray(images)))
        x = (x / 255.0 - self._mean) / self._std  # [n, 3, H, W]
        grid = [1, self.cfg.model.image_height // PATCH, self.cfg.model.image_width // PATCH]
        return torch.cat([patchify(img) for img in x]), torch.tensor([grid] * len(x), dtype=torch.long)

    def _resize(self, images: torch.Tensor) -> torch.Tensor:
        """uint8 [n, h, w, 3] -> float [n, 3, H, W] at the configured size, 0..255."""
        x = images.permute(0, 3, 1, 2).float()
        size = (self.cfg.model.image_height, self.cfg.model.image_width)
        if x.shape[-2:] != size:
            x = F.interpolate(x, size=size, mode="bicubic", antialias=True, align_corners=False).clamp(0, 255)
        return x

    # -- the batch --------------------------------------------------------------------
    def __call__(self, samples: Sequence[dict[str, Any]], targets: bool = True) -> ModelBatch:
        if not samples:
            raise ValueError("processor: empty list of samples")
        seqs = [self._sequence(s, targets) for s in samples]
        L = max(len(q["input_ids"]) for q in seqs)

        def pad(key: str, value: int) -> torch.Tensor:  # left padding
            return torch.tensor([[value] * (L - len(q[key])) + q[key] for q in seqs], dtype=torch.long)

        input_ids = pad("input_ids", self.ids.pad)
        attention = torch.tensor([[0] * (L - len(q["input_ids"])) + [1] * len(q["input_ids"]) for q in seqs])
        grid = [1, self.cfg.model.image_height // PATCH, self.cfg.model.image_width // PATCH]
        n_img = [q["n_img"] for q in seqs]
        batch = ModelBatch(
            input_ids=input_ids,
            attention_mask=attention,
            mm_token_type_ids=pad("mm", 0).int(),
            query_mask=input_ids == self.ids.world_query,
            prompt_lengths=torch.tensor([q["prompt_len"] for q in seqs]),
            image_grid_thw=torch.tensor([grid] * sum(n_img), dtype=torch.long),
            vision_tokens=[n * self.tokens_per_image for n in n_img],
            speed=torch.tensor([_scalar(s, "speed", f"sample {i}") for i, s in enumerate(samples)],
                               dtype=torch.float32),
            meta=[{"clip": s.get("clip"), "frame": s.get("frame"),  # + what the metrics need, passed through
                   **({"future_boxes": s["future_boxes"]} if "future_boxes" in s else {})} for s in samples],
        )
        if self.cfg.model.ego_embedding:
            batch.ego = torch.from_numpy(np.stack([q["ego"] for q in seqs]))
        cached = ["image_embeds" in s for s in samples]
        if all(cached):
            batch.image_embeds = torch.cat([torch.as_tensor(s["image_embeds"]) for s in samples])
            for s, n in zip(samples, batch.vision_tokens, strict=True):
                if s["image_embeds"].shape[0] != n:
                    raise SampleError(f"sample {s.get('clip')}:{s.get('frame')}: key 'image_embeds' has "
                                      f"{s['image_embeds'].shape[0]} rows, expected {n}")
        elif any(cached):
            raise SampleError("processor: some samples carry 'image_embeds' and some do not; cache all or none")
        else:
            batch.pixel_values = torch.cat([self._pixels(s, f"sample {s.get('clip')}:{s.get('frame')}")
                                            for s in samples])
        if targets:
            batch.labels = pad("labels", IGNORE)
            batch.label_kind = pad("kind", KIND_NONE)
            batch.waypoints = torch.stack([torch.as_tensor(np.asarray(s["waypoints"], dtype=np.float32))
                                           for s in samples])
            batch.clipped_waypoints = sum(q["clipped"] for q in seqs)
            batch.cot_truncated = sum(q["truncated"] for q in seqs)
            if self.world.has_target:
                batch.world_target = torch.stack([q["world_target"] for q in seqs])
            for head, key in FLAG_HEADS.values():
                if not getattr(self.cfg.model, head):
                    continue
                missing = [f"{s.get('clip')}:{s.get('frame')}" for s in samples if key not in s]
                if missing:
                    raise SampleError(f"sample {missing[0]}: key '{key}' missing (model.{head} is on)")
                setattr(batch, key, torch.stack([torch.as_tensor(np.asarray(s[key], dtype=np.float32))
                                                 for s in samples]))
        return batch

    def token_budget(self, sample: dict[str, Any]) -> dict[str, int]:
        """Tokens of one training sequence by component: vision (image tokens and their
        markers), world (queries or codes with brackets), cot, trajectory (markers, actions,
        end), text (prompt and ego text) and total."""
        return self._sequence(sample, targets=True)["budget"]


# -- helpers ----------------------------------------------------------------------------
def _count(seq: list) -> int:
    return sum(len(toks) for toks, *_ in seq)


def _cut(seq: list, n: int) -> list:
    """The first n tokens of a segment list."""
    out, left = [], n
    for toks, *rest in seq:
        if left <= 0:
            break
        out.append((toks[:left], *rest))
        left -= len(toks)
    return out


def _budget(seq: list, ids: TokenIds) -> dict[str, int]:
    b = {"vision": 0, "world": 0, "cot": 0, "trajectory": 0, "text": 0}
    vision = {ids.vision_start, ids.vision_end, ids.image_pad}
    world = {ids.world_start, ids.world_query, ids.world_end, ids.code_start, ids.code_end}
    for toks, _, kind, labelled in seq:
        for t in toks:
            if t in vision:
                b["vision"] += 1
            elif t in world or (labelled and kind == KIND_CODE):
                b["world"] += 1
            elif labelled and kind == KIND_COT:
                b["cot"] += 1
            elif t == ids.traj_start or (labelled and kind == KIND_TRAJ):
                b["trajectory"] += 1
            else:
                b["text"] += 1
    b["total"] = sum(b.values())
    return b


def _images(s: dict[str, Any], key: str, name: str) -> np.ndarray:
    if key not in s:
        raise SampleError(f"{name}: key {key!r} missing")
    a = np.asarray(s[key])
    if a.ndim != 4 or a.shape[-1] != 3 or a.dtype != np.uint8 or a.shape[0] < 1:
        raise SampleError(f"{name}: key {key!r} must be uint8 [N, H, W, 3], got {a.dtype} {a.shape}")
    return a


def _get(s: dict[str, Any], key: str, name: str, shape: tuple[int, ...]) -> np.ndarray:
    if key not in s:
        raise SampleError(f"{name}: key {key!r} missing")
    a = np.asarray(s[key], dtype=np.float64)
    if a.shape != shape or not np.isfinite(a).all():
        raise SampleError(f"{name}: key {key!r} must be finite {list(shape)}, got shape {a.shape}")
    return a


def _scalar(s: dict[str, Any], key: str, name: str) -> float:
    if key not in s:
        raise SampleError(f"{name}: key {key!r} missing")
    v = float(np.asarray(s[key]))
    if not np.isfinite(v):
        raise SampleError(f"{name}: key {key!r} is not finite ({v})")
    return v
