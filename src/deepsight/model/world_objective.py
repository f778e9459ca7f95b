"""The world objective (Sec. 3.2): everything the world switch changes, behind one interface.

`world_objective(spec)` picks one from `WorldSpec.mode` (conf/world/*), once; the tokenizer,
the processor and the model ask it and hold no branch on the mode:

- `NoWorld` (world=none): adds nothing.
- `FeatureWorld` (DINOv3, the paper's): F x T learnable queries between <|world_start|>
  and <|world_end|> in the prompt, written into the input embeddings; a linear head maps
  the hidden states at the queries to the D-dim target features, L_world = MSE (Eq. 2).
  Nothing is generated: the features are read off the prefill.
- `CodeWorld` (VQ-VAE, the FSDrive-style baseline): F x T codebook tokens as vocabulary,
  generated first (after <|code_start|>, teacher-forced in training), L_world = CE over
  them; a generated span that is not all codes fails the generation.

Each objective says what it adds to the vocabulary (`token_strings`), the prompt
(`prompt_tokens`) and the labelled span after it (`target_segments`); how it changes the
input embeddings (`embed`), the loss (`loss`) and decoding (`grammar`, `masks`, `read`,
`finish`). Its parameters live on the model under their historical names
(`world_queries`, `world_head`): checkpoints load as before, and the parameter order, and
so training, is the same bit for bit.
"""

from __future__ import annotations

from collections.abc import Generator, Iterable
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from deepsight.model.config import WorldSpec

if TYPE_CHECKING:  # the model and the ids, for annotations only (they import this module)
    from deepsight.model.tokenizer import TokenIds

IGNORE = -100  # label of a token that feeds no loss
# label_kind values: which loss a target token feeds
KIND_NONE, KIND_COT, KIND_TRAJ, KIND_CODE = 0, 1, 2, 3

Segment = tuple[list[int], int, bool]  # (token ids, label kind, labelled)


class NoWorld:
    """world=none, and the interface every objective implements."""

    mode = "none"
    has_target = False  # True: training samples carry a `world_target`
    generates = False  # True: generation starts inside the world span (its tokens come first)

    def __init__(self, spec: WorldSpec):
        self.spec = spec

    # -- vocabulary and sequence (tokenizer, processor) -------------------------------------
    def token_strings(self) -> list[str]:
        """Tokens this objective adds to the vocabulary, in id order."""
        return []

    def prompt_tokens(self, ids: TokenIds) -> list[int]:
        """Its part of the prompt, after the ego text."""
        return []

    def target_segments(self, ids: TokenIds, target: Any) -> list[Segment]:
        """Its labelled tokens after the prompt (training sequences only)."""
        return []

    def target_error(self, target: Any) -> str | None:
        """Why a sample's `world_target` is unusable (None: it is fine)."""
        return None

    def target_tensor(self, target: Any) -> torch.Tensor:
        """A checked `world_target` as the batch holds it."""
        return torch.as_tensor(np.asarray(target))

    def fake_target(self, random: bool = False) -> torch.Tensor | None:
        """A well-formed `world_target` that no encoder made: zeros, or draws from torch's
        global generator (benchmarks, and probes where the target feeds only the loss)."""
        return None

    # -- the model ------------------------------------------------------------------
    def attach(self, model: nn.Module, hidden: int, dtype: torch.dtype) -> None:
        """Create its parameters on the model."""

    def embed(self, model: nn.Module, x: torch.Tensor, input_ids: torch.Tensor) -> torch.Tensor:
        """Input embeddings [B, L, H] with its placeholders written in."""
        return x

    def loss(self, model: nn.Module, h: torch.Tensor, query_mask: torch.Tensor, world_target: torch.Tensor | None,
             logits: torch.Tensor, ce: torch.Tensor, kind: torch.Tensor,
             ) -> tuple[torch.Tensor | None, torch.Tensor | None, torch.Tensor | None]:
        """(L_world or None, predicted features [B, F, T, D] or None, code logits [B, F*T, codebook]
        or None) from the last hidden states h [B, L, H] and the per-target logits / CE."""
        return None, None, None

    def masks(self, ids: TokenIds) -> dict[str, Iterable[int]]:
        """Allowed token ids per constrained choice that `grammar` requests by name."""
        return {}

    def grammar(self, ids: TokenIds, choose: Any, force: Any) -> Generator[Any, int, list[int]]:
        """Its generated span, as requests for `DeepSightModel._grammar`; returns the tokens."""
        return []
        yield  # a generator that requests nothing

    def read(self, model: nn.Module, hidden: torch.Tensor, prompt_ids: torch.Tensor) -> torch.Tensor | None:
        """World prediction [B, F, T, D] from the prefill's hidden states (features only)."""
        return None

    def finish(self, ids: TokenIds, tokens: list[int]) -> tuple[torch.Tensor | None, str | None]:
        """A generated span -> (codes [F, T], -1 where not a code; the error if malformed)."""
        return None, None


class FeatureWorld(NoWorld):
    """Learnable queries regressed onto the target encoder's features (DINOv3)."""

    mode = "features"
    has_target = True

    def prompt_tokens(self, ids: TokenIds) -> list[int]:
        return [ids.world_start] + [ids.world_query] * self.spec.num_tokens + [ids.world_end]

    def target_error(self, target: Any) -> str | None:
        t, w = torch.as_tensor(np.asarray(target)), self.spec
        if tuple(t.shape) != (w.frames, w.tokens_per_frame, w.dim) or not t.is_floating_point():
            return (f"key 'world_target' must be float [{w.frames}, {w.tokens_per_frame}, {w.dim}], "
                    f"got {t.dtype} {tuple(t.shape)}")
        return None

    def target_tensor(self, target: Any) -> torch.Tensor:
        return torch.as_tensor(np.asarray(target)).float()

    def fake_target(self, random: bool = False) -> torch.Tensor:
        shape = (self.spec.frames, self.spec.tokens_per_frame, self.spec.dim)
        return torch.randn(shape) if random else torch.zeros(shape)

    def attach(self, model: nn.Module, hidden: int, dtype: torch.dtype) -> None:
        w = self.spec
        # Q_world: one learnable token per (frame, target token), same scale as the embeddings
        model.world_queries = nn.Parameter((torch.randn(w.frames, w.tokens_per_frame, hidden) * 0.02).to(dtype))
        model.world_head = nn.Linear(hidden, w.dim).to(dtype)  # Eq. 2's projection to the targets

    def embed(self, model: nn.Module, x: torch.Tensor, input_ids: torch.Tensor) -> torch.Tensor:
        q = model.world_queries.reshape(1, -1, x.shape[-1]).expand(x.shape[0], -1, -1)  # [B, F*T, H]
        return x.masked_scatter((input_ids == model.ids.world_query).unsqueeze(-1), q.to(x.dtype))

    def _head(self, model: nn.Module, q: torch.Tensor, batch_size: int) -> torch.Tensor:
        w = self.spec
        return model.world_head(q.view(batch_size, w.frames, w.tokens_per_frame, -1))  # [B, F, T, D]

    def loss(self, model, h, query_mask, world_target, logits, ce, kind):
        pred = self._head(model, h[query_mask], h.shape[0])
        return F.mse_loss(pred.float(), world_target.float()), pred, None

    def read(self, model, hidden, prompt_ids):
        return self._head(model, hidden[prompt_ids == model.ids.world_query], hidden.shape[0])


class CodeWorld(NoWorld):
    """Codebook indices as tokens, generated before everything else (VQ-VAE, FSDrive-style)."""

    mode = "codes"
    has_target = True
    generates = True

    def token_strings(self) -> list[str]:
        return [f"<|code_{i}|>" for i in range(self.spec.codebook_size)]

    def prompt_tokens(self, ids: TokenIds) -> list[int]:
        return [ids.code_start]

    def target_segments(self, ids: TokenIds, target: Any) -> list[Segment]:
        codes = torch.as_tensor(np.asarray(target)).reshape(-1).tolist()
        return [([ids.code_first + c for c in codes], KIND_CODE, True), ([ids.code_end], KIND_NONE, False)]

    def target_error(self, target: Any) -> str | None:
        c, w = torch.as_tensor(np.asarray(target)), self.spec
        if tuple(c.shape) != (w.frames, w.tokens_per_frame) or c.is_floating_point():
            return (f"key 'world_target' must be int [{w.frames}, {w.tokens_per_frame}] codes, "
                    f"got {c.dtype} {tuple(c.shape)}")
        if c.min() < 0 or c.max() >= w.codebook_size:
            return f"key 'world_target' has codes outside [0, {w.codebook_size})"
        return None

    def target_tensor(self, target: Any) -> torch.Tensor:
        return torch.as_tensor(np.asarray(target)).long()

    def fake_target(self, random: bool = False) -> torch.Tensor:
        shape = (self.spec.frames, self.spec.tokens_per_frame)
        return torch.randint(0, self.spec.codebook_size, shape) if random else torch.zeros(shape, dtype=torch.long)

    def loss(self, model, h, query_mask, world_target, logits, ce, kind):
        c0, n = model.ids.code_first, model.ids.code_count
        code_logits = logits[kind == KIND_CODE].view(h.shape[0], self.spec.num_tokens, -1)[..., c0: c0 + n]
        return ce[kind == KIND_CODE].mean(), None, code_logits

    def masks(self, ids: TokenIds) -> dict[str, Iterable[int]]:
        return {"code": range(ids.code_first, ids.code_first + ids.code_count)}

    def grammar(self, ids, choose, force):
        codes = []
        for _ in range(self.spec.num_tokens):  # one token per code
            codes.append((yield choose("code")))
        yield force(ids.code_end)
        return codes

    def finish(self, ids, tokens):
        w = self.spec
        c = torch.tensor(tokens) - ids.code_first
        bad = (c < 0) | (c >= ids.code_count)
        error = f"world span: {int(bad.sum())} of {w.num_tokens} tokens are not codes" if bad.any() else None
        return c.masked_fill(bad, -1).view(w.frames, w.tokens_per_frame), error


OBJECTIVES: dict[str, type[NoWorld]] = {"none": NoWorld, "features": FeatureWorld, "codes": CodeWorld}


def world_objective(spec: WorldSpec) -> NoWorld:
    """The objective of `spec.mode` (WorldSpec has checked the mode)."""
    return OBJECTIVES[spec.mode](spec)
