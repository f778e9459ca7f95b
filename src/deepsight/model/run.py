"""Load a trained run back: the model, its processor and how its samples were built.

    run = load_run("runs/train/full/seed0")        # a run folder (checkpoints/last.ckpt)
    run = load_run("runs/.../checkpoints/best.ckpt")
    run.model, run.processor, run.inputs            # eval mode, on the CPU

Everything comes from what the run recorded in its checkpoint's hyperparameters (written
by `deepsight.train` through `DeepSightLitModule`), never from today's configs: the
model config, the tokenizer itself (the tiny BPE's JSON is stored whole; a pretrained
Qwen's is reloaded from its recorded local folder), and `inputs`, the sample settings
(cameras, history camera, padded history, yaw offset, the clips' JPEG quality) and the
fingerprints of the frozen vision tower and the world-target encoder. Weights load with
`torch.load(weights_only=True)`; the vision tower's weights are checked against their
recorded fingerprint.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from transformers import PreTrainedTokenizerBase, PreTrainedTokenizerFast

from deepsight.cache import hash_weights
from deepsight.model.config import DeepSightConfig
from deepsight.model.deepsight import DeepSightModel
from deepsight.model.processor import DeepSightProcessor

TRAIN_CMD = "python -m deepsight.train"


class RunError(FileNotFoundError):
    """A run that cannot be loaded; the message names the missing piece and the command
    that makes it."""


def tokenizer_record(tokenizer: PreTrainedTokenizerBase, cfg: DeepSightConfig) -> dict[str, Any]:
    """What rebuilds `tokenizer`: the tiny BPE whole, or the local Qwen folder."""
    m = cfg.model
    if m.backbone == "qwen2_5_vl_3b" and m.pretrained:
        return {"kind": "qwen", "pretrained": str(m.pretrained)}
    return {"kind": "tiny", "json": tokenizer.backend_tokenizer.to_str(),
            "pad": tokenizer.pad_token, "eos": tokenizer.eos_token}


def tokenizer_from_record(rec: dict[str, Any], cfg: DeepSightConfig) -> PreTrainedTokenizerBase:
    from deepsight.model.tokenizer import qwen_tokenizer, special_tokens

    if rec.get("kind") == "qwen":
        return qwen_tokenizer(rec["pretrained"], special_tokens(cfg))
    if rec.get("kind") == "tiny":
        from tokenizers import Tokenizer

        return PreTrainedTokenizerFast(tokenizer_object=Tokenizer.from_str(rec["json"]), pad_token=rec["pad"],
                                       eos_token=rec["eos"])
    raise RunError(f"tokenizer record of kind {rec.get('kind')!r}: expected 'tiny' or 'qwen'")


def build_model(model_config: dict[str, Any], tokenizer: dict[str, Any]) -> DeepSightModel:
    """The (untrained) model a run's hyperparameters describe; its weights come after."""
    cfg = DeepSightConfig.from_dict(model_config)
    return DeepSightModel.from_config(cfg, tokenizer=tokenizer_from_record(tokenizer, cfg))


def config_record(cfg: DeepSightConfig) -> dict[str, Any]:
    return asdict(cfg)


@dataclass
class LoadedRun:
    model: DeepSightModel  # eval mode
    processor: DeepSightProcessor
    inputs: dict[str, Any]  # how the run's samples were built (see the module doc)
    checkpoint: Path
    run_dir: Path | None
    results: dict[str, Any] = field(default_factory=dict)  # results.json, when the run has one

    @property
    def name(self) -> str:
        r = self.results
        return f"{r.get('name', '?')}/seed{r.get('seed', '?')}" if r else str(self.checkpoint)


def find_checkpoint(path: str | Path, which: str = "last") -> tuple[Path, Path | None]:
    """(checkpoint file, run folder or None) for a run folder or a .ckpt file."""
    p = Path(path)
    if p.is_file():
        run_dir = p.parent.parent if p.parent.name == "checkpoints" else None
        return p, run_dir
    if not p.exists():
        raise RunError(f"{p}: no such run folder or checkpoint (train one: {TRAIN_CMD} +ablation=full)")
    ckpt = p / "checkpoints" / f"{which}.ckpt"
    if not ckpt.is_file():
        have = sorted(x.name for x in (p / "checkpoints").glob("*.ckpt")) if (p / "checkpoints").is_dir() else []
        raise RunError(f"{ckpt}: the run has no {which!r} checkpoint (it has {have or 'none'}); "
                       f"train it: {TRAIN_CMD} with the run's config, or pick agent.checkpoint=last|best")
    return ckpt, p


def load_run(path: str | Path, checkpoint: str = "last", device: str | torch.device = "cpu") -> LoadedRun:
    """Rebuild a trained run from `path` (a run folder or a .ckpt): see the module doc."""
    ckpt_path, run_dir = find_checkpoint(path, checkpoint)
    try:
        ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=True)
    except Exception as e:  # a truncated or foreign file: say which
        raise RunError(f"{ckpt_path}: not a readable checkpoint ({type(e).__name__}: {e})") from e
    hp = ckpt.get("hyper_parameters") or {}
    missing = [k for k in ("model_config", "tokenizer", "inputs") if k not in hp]
    if missing:
        raise RunError(f"{ckpt_path}: the checkpoint lacks {missing} in its hyperparameters (trained before runs "
                       f"recorded them): train it again with {TRAIN_CMD} ... overwrite=true")
    model = build_model(hp["model_config"], hp["tokenizer"])
    state = {k.removeprefix("model."): v for k, v in ckpt["state_dict"].items()}
    model.load_state_dict(state, strict=True)
    model.to(device).eval()
    inputs = dict(hp["inputs"])
    want = inputs.get("vision_tower")
    if want and hash_weights(model.vision_tower) != want:
        raise RunError(f"{ckpt_path}: the vision tower's weights do not match the fingerprint the run recorded "
                       f"({want}); the checkpoint is damaged or was edited")
    results = {}
    if run_dir is not None and (run_dir / "results.json").is_file():
        results = json.loads((run_dir / "results.json").read_text())
    return LoadedRun(model, model.make_processor(), inputs, ckpt_path, run_dir, results)
