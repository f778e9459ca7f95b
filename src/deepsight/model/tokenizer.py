"""Tokenizers: a small byte-level BPE for the tiny backbone, Qwen's own for Qwen2.5-VL.

Both get the same special tokens (`special_tokens`): Qwen's vision markers, the
world-query placeholder and its brackets, the code-span brackets and (codes mode) the
codebook tokens, the CoT markers and placeholder, the trajectory brackets and the action
tokens. `TokenIds` resolves their ids once for the processor and the model.

The tiny BPE is trained offline (tokenizers' BpeTrainer) on `text.tokenizer_corpus`,
deterministically, and cached under `<cache>/<hash>/tokenizer.json`, the hash covering the
corpus, the size and the special tokens, so a changed config never reads a stale file.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
from transformers import AutoTokenizer, PreTrainedTokenizerBase, PreTrainedTokenizerFast

from deepsight.atomic import atomic_path
from deepsight.model.action_tokens import ActionTokenizer
from deepsight.model.config import DeepSightConfig, prompt_text
from deepsight.model.text import tokenizer_corpus
from deepsight.model.world_objective import world_objective

TOKENIZER_VERSION = 2  # bump when the corpus or the training recipe changes

PAD, EOS = "<|endoftext|>", "<|im_end|>"
VISION = ("<|vision_start|>", "<|vision_end|>", "<|image_pad|>", "<|video_pad|>")  # Qwen's
MARKERS = ("<|world_start|>", "<|world_query|>", "<|world_end|>", "<|code_start|>", "<|code_end|>",
           "<think>", "</think>", "<|cot_none|>", "<|traj_start|>", "<|traj_end|>", "<|ego_state|>")


def special_tokens(cfg: DeepSightConfig) -> list[str]:
    """Every token the model needs beyond plain text, in a fixed order."""
    return [PAD, EOS, *VISION, *MARKERS, *ActionTokenizer(cfg.actions).token_strings(),
            *world_objective(cfg.world).token_strings()]


@dataclass(frozen=True)
class TokenIds:
    """The ids of the special tokens in one tokenizer."""

    pad: int
    eos: int
    vision_start: int
    vision_end: int
    image_pad: int
    video_pad: int
    world_start: int
    world_query: int
    world_end: int
    code_start: int
    code_end: int
    think_start: int
    think_end: int
    cot_none: int
    traj_start: int
    traj_end: int
    ego_state: int
    action_first: int  # action tokens are contiguous: [action_first, action_first + n)
    action_count: int
    code_first: int | None  # codebook tokens (codes mode), contiguous
    code_count: int
    vocab_size: int  # len(tokenizer)

    @classmethod
    def resolve(cls, tok: PreTrainedTokenizerBase, cfg: DeepSightConfig) -> TokenIds:
        def one(t: str) -> int:
            i = tok.convert_tokens_to_ids(t)
            if i is None or i == tok.unk_token_id or tok.convert_ids_to_tokens(i) != t:
                raise ValueError(f"tokenizer has no token {t!r}: build it with build_tokenizer")
            return int(i)

        def block(names: list[str]) -> int:
            ids = [one(t) for t in names]
            if ids != list(range(ids[0], ids[0] + len(ids))):
                raise ValueError(f"tokens {names[0]} .. {names[-1]} are not contiguous ids")
            return ids[0]

        acts = ActionTokenizer(cfg.actions).token_strings()
        codes = world_objective(cfg.world).token_strings()
        names = ("pad", "eos", "vision_start", "vision_end", "image_pad", "video_pad", "world_start",
                 "world_query", "world_end", "code_start", "code_end", "think_start", "think_end",
                 "cot_none", "traj_start", "traj_end", "ego_state")
        return cls(**dict(zip(names, (one(t) for t in (PAD, EOS, *VISION, *MARKERS)), strict=True)),
                   action_first=block(acts), action_count=len(acts),
                   code_first=block(codes) if codes else None, code_count=len(codes), vocab_size=len(tok))


def build_tokenizer(cfg: DeepSightConfig, extra_texts: Sequence[str] = ()) -> PreTrainedTokenizerFast:
    """The tokenizer for `cfg.model.backbone`, with every special token added.

    qwen2_5_vl_3b with `pretrained`: Qwen's tokenizer from that local directory. Otherwise
    (tiny, or a randomly initialised 3B) the cached tiny BPE; `extra_texts` (e.g. the
    training set's CoT strings) join its corpus.
    """
    m = cfg.model
    if m.backbone == "qwen2_5_vl_3b" and m.pretrained:
        return qwen_tokenizer(m.pretrained, special_tokens(cfg))
    return tiny_tokenizer(tokenizer_corpus(prompt_text(cfg), m.text_decimals, far=m.ego_far_route) + list(extra_texts),
                          m.tiny_vocab, special_tokens(cfg), m.tokenizer_cache)


def qwen_tokenizer(path: str | Path, specials: Sequence[str]) -> PreTrainedTokenizerFast:
    """Qwen's tokenizer from a local directory (never a hub), plus our special tokens.

    Qwen's own vision tokens already exist with the ids the model config expects; only the
    missing ones are added, after Qwen's vocabulary.
    """
    if not Path(path).is_dir():
        raise FileNotFoundError(f"model.pretrained={path}: not a local directory")
    tok = AutoTokenizer.from_pretrained(str(path), local_files_only=True)
    have = tok.get_vocab()
    tok.add_tokens([t for t in specials if t not in have], special_tokens=True)
    if tok.pad_token is None:
        tok.pad_token = PAD
    return tok


def tiny_tokenizer(corpus: Sequence[str], vocab_size: int, specials: Sequence[str],
                   cache_dir: str | Path) -> PreTrainedTokenizerFast:
    """A byte-level BPE trained on `corpus` (special tokens first, ids 0..), cached by hash."""
    key = hashlib.sha256(json.dumps({"v": TOKENIZER_VERSION, "vocab": vocab_size, "specials": list(specials),
                                     "corpus": list(corpus)}).encode()).hexdigest()[:16]
    path = Path(cache_dir) / key / "tokenizer.json"
    if not path.exists():
        bpe = Tokenizer(models.BPE())
        # digits one by one, as Qwen's own pre-tokenizer splits them: every number is then
        # spelled with the same ten tokens instead of arbitrary multi-digit merges
        bpe.pre_tokenizer = pre_tokenizers.Sequence([pre_tokenizers.Digits(individual_digits=True),
                                                     pre_tokenizers.ByteLevel(add_prefix_space=False)])
        bpe.decoder = decoders.ByteLevel()
        trainer = trainers.BpeTrainer(vocab_size=len(specials) + vocab_size, special_tokens=list(specials),
                                      initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
                                      show_progress=False)
        bpe.train_from_iterator(corpus, trainer=trainer)
        with atomic_path(path) as tmp:  # parallel sweep jobs may build the same file at once
            bpe.save(str(tmp))
    return PreTrainedTokenizerFast(tokenizer_file=str(path), pad_token=PAD, eos_token=EOS)
