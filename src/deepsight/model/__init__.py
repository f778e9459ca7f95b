"""The DeepSight model (paper Sec. 3): Qwen2.5-VL + world queries + world head + action tokens.

    cfg = DeepSightConfig.from_dict({"model": {...}, "world": {...}, "actions": {...}, "loss": {...}})
    model = DeepSightModel.from_config(cfg)          # tokenizer built (tiny BPE) or loaded (Qwen)
    processor = model.make_processor()               # collate_fn: list[sample dict] -> ModelBatch
    out = model(processor(samples))                  # out.loss, out.losses["traj" | "cot" | "world"]
    preds = model.predict(batch)                     # list[Prediction]: waypoints [4, 2], ok, cot, ...
    run = load_run("runs/train/full/seed0")          # a trained run back: run.model, run.processor, run.inputs
"""

from deepsight.model.action_tokens import ActionTokenizer, DecodeResult, EncodeResult
from deepsight.model.config import (
    ActionTokenConfig,
    ConfigError,
    DeepSightConfig,
    LossWeights,
    ModelConfig,
    WorldSpec,
)
from deepsight.model.deepsight import DeepSightModel, DeepSightOutput, Prediction
from deepsight.model.processor import DeepSightProcessor, ModelBatch, SampleError
from deepsight.model.run import LoadedRun, RunError, load_run
from deepsight.model.tokenizer import TokenIds, build_tokenizer

__all__ = [
    "ActionTokenConfig", "ActionTokenizer", "ConfigError", "DecodeResult", "DeepSightConfig", "DeepSightModel",
    "DeepSightOutput", "DeepSightProcessor", "EncodeResult", "LoadedRun", "LossWeights", "ModelBatch", "ModelConfig",
    "Prediction", "RunError", "SampleError", "TokenIds", "WorldSpec", "build_tokenizer", "load_run",
]
