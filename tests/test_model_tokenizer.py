"""Tokenizers: deterministic cached tiny BPE, special tokens, Qwen's path from a local folder."""

from __future__ import annotations

from transformers import PreTrainedTokenizerFast

from deepsight.model.tokenizer import (
    MARKERS,
    VISION,
    TokenIds,
    build_tokenizer,
    qwen_tokenizer,
    special_tokens,
)
from tests.test_model_common import tiny_cfg

TEXT = " speed +05.2 m/s, acceleration +00.0 -00.3, target +12.4 +00.0, command follow lane."


def test_tiny_bpe_is_deterministic_and_cached(tmp_path):
    cfg = tiny_cfg(tmp_path / "a")
    tok = build_tokenizer(cfg)
    files = list((tmp_path / "a" / "tok").glob("*/tokenizer.json"))
    assert len(files) == 1
    stamp = files[0].stat().st_mtime_ns
    again = build_tokenizer(cfg)  # read from the cache, not retrained
    assert files[0].stat().st_mtime_ns == stamp and again.get_vocab() == tok.get_vocab()
    other = build_tokenizer(tiny_cfg(tmp_path / "b"))  # trained afresh elsewhere: same result
    assert other.get_vocab() == tok.get_vocab()
    assert files[0].read_text() == next((tmp_path / "b" / "tok").glob("*/tokenizer.json")).read_text()
    # a different config is a different file (the hash covers the special tokens)
    build_tokenizer(tiny_cfg(tmp_path / "a", world="codes"))
    assert len(list((tmp_path / "a" / "tok").glob("*/tokenizer.json"))) == 2


def test_tiny_bpe_encodes_driving_text_compactly(tmp_path):
    tok = build_tokenizer(tiny_cfg(tmp_path))
    ids = tok(TEXT, add_special_tokens=False)["input_ids"]
    assert tok.decode(ids) == TEXT
    assert len(ids) < len(TEXT) / 2  # merges learnt: words are tokens, not bytes
    assert tok.convert_ids_to_tokens(tok(" acceleration", add_special_tokens=False)["input_ids"]) == ["Ġacceleration"]
    odd = "Zebra crossing, ü 123!"  # byte-level: unseen text still round-trips
    assert tok.decode(tok(odd, add_special_tokens=False)["input_ids"]) == odd


def test_special_tokens_and_ids(tmp_path):
    cfg = tiny_cfg(tmp_path, world="codes")
    tok = build_tokenizer(cfg)
    ids = TokenIds.resolve(tok, cfg)
    assert ids.action_count == 32 * 16 and ids.code_count == 16 and ids.vocab_size == len(tok)
    assert tok.convert_ids_to_tokens(ids.action_first + 5) == "<|act_5|>"
    assert tok.convert_ids_to_tokens(ids.code_first + 15) == "<|code_15|>"
    assert tok.convert_ids_to_tokens([ids.image_pad, ids.world_query, ids.cot_none]) == \
        ["<|image_pad|>", "<|world_query|>", "<|cot_none|>"]
    # special tokens are atomic inside text
    e = tok("<think>stop</think><|act_3|>", add_special_tokens=False)["input_ids"]
    assert e[0] == ids.think_start and e[-2] == ids.think_end and e[-1] == ids.action_first + 3
    assert len(set(special_tokens(cfg))) == len(special_tokens(cfg))


def test_qwen_path_keeps_vision_ids_and_appends_ours(tmp_path):
    """A stand-in for a local Qwen folder: a saved tokenizer whose vision tokens sit at
    fixed ids, and none of our markers or action tokens."""
    from tokenizers import Tokenizer, models, pre_tokenizers

    vocab = {chr(ord("a") + i): i for i in range(26)} | {"<|endoftext|>": 26, "<|im_end|>": 27}
    vocab |= {t: 28 + i for i, t in enumerate(VISION)}
    base = Tokenizer(models.BPE(vocab=vocab, merges=[]))
    base.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    base.add_special_tokens(["<|endoftext|>", "<|im_end|>", *VISION])
    qwen_dir = tmp_path / "Qwen2.5-VL-3B-Instruct"
    PreTrainedTokenizerFast(tokenizer_object=base, eos_token="<|im_end|>").save_pretrained(qwen_dir)

    cfg = tiny_cfg(tmp_path)
    tok = qwen_tokenizer(qwen_dir, special_tokens(cfg))
    ids = TokenIds.resolve(tok, cfg)
    assert (ids.vision_start, ids.vision_end, ids.image_pad, ids.video_pad) == (28, 29, 30, 31)  # unchanged
    assert ids.pad == 26 and ids.world_start >= 32 and ids.action_first > ids.traj_end
    assert len(tok) == 32 + len(MARKERS) + 512
