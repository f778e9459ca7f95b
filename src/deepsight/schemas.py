"""Structured configs (Hydra ConfigStore): the dataclasses that consume a config group are
its schema, so the YAML holds only choices and overrides, and a bad override fails when the
config is composed, naming the key (`optim.lr=fast`), before any work.

`train_schema` types the root of conf/train.yaml: its own keys, `optim`
(`lit_module.OptimConfig`), `loss` (`model.config.LossWeights`) and `actions`
(`model.config.ActionTokenConfig`). The groups register their own schemas where their
records live (the data group: `deepsight.data.config`; the world group:
`deepsight.targets.config`; the cot group: `deepsight.cot.pipeline.CotConfig`); importing this module
registers every schema the training config composes (the training CLI and tests do).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore

import deepsight.cot.pipeline  # noqa: F401  (registers the cot group's schema)
import deepsight.data.config  # noqa: F401  (registers the data group's schema)
import deepsight.targets.config  # noqa: F401  (registers the world group's schemas)
from deepsight.lit_module import OptimConfig
from deepsight.model.config import ActionTokenConfig, LossWeights


@dataclass
class TrainConfig:
    name: str = "default"  # each ablation file sets its own; runs land in runs/train/<name>/seed<seed>
    seed: int = 0
    ckpt_path: str | None = None  # last: resume this run's checkpoints/last.ckpt | a checkpoint path
    overwrite: bool = False  # a run dir with a finished results.json is not trained again unless true
    threads: int | None = None  # torch CPU threads (null: torch's default)
    require_prepared: bool = False  # a missing clip set or cache is an error naming `python -m deepsight.prepare`
    loss: LossWeights = field(default_factory=LossWeights)  # Eq. 5
    actions: ActionTokenConfig = field(default_factory=ActionTokenConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    # config groups, typed by their own files
    paths: Any = None
    data: Any = None
    model: Any = None
    world: Any = None
    cot: Any = None
    trainer: Any = None
    logger: Any = None
    callbacks: Any = None
    sweep: Any = None  # the size's settings for table sweeps (conf/size/*.yaml; deepsight.sweep reads them)


ConfigStore.instance().store(name="train_schema", node=TrainConfig)
