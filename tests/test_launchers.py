"""The SLURM launcher configs compose with the training config, and the multi-node one
takes its shape from the trainer group (one task per GPU, as Lightning's SLURM
environment needs)."""

from __future__ import annotations

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf
from omegaconf.errors import InterpolationValidationError

import deepsight.schemas  # noqa: F401  (registers the training schemas)
from deepsight.config import CONF_DIR


def _launcher(overrides: list[str]):
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
            cfg = compose("train", overrides=overrides, return_hydra_config=True)
            return OmegaConf.to_container(cfg.hydra.launcher, resolve=True), cfg
    finally:
        GlobalHydra.instance().clear()


def test_multinode_launcher_follows_the_trainer():
    launcher, cfg = _launcher(["hydra/launcher=slurm_multinode", "hydra.launcher.partition=gpu", "trainer=fsdp",
                               "trainer.num_nodes=2", "trainer.devices=8", "+ablation=full"])
    assert launcher["_target_"].endswith("SlurmLauncher")
    assert (launcher["nodes"], launcher["tasks_per_node"], launcher["gpus_per_node"]) == (2, 8, 8)
    assert launcher["partition"] == "gpu"
    assert cfg.trainer.strategy == "fsdp" and cfg.trainer.precision == "bf16-mixed"


def test_multinode_launcher_needs_a_device_count():
    # trainer.devices=auto cannot size a SLURM allocation: the launcher's typed
    # tasks_per_node refuses it when the config is resolved, naming the key
    with pytest.raises(InterpolationValidationError, match=r"hydra\.launcher\.(tasks|gpus)_per_node"):
        _launcher(["hydra/launcher=slurm_multinode", "trainer=ddp", "trainer.num_nodes=2"])


def test_single_gpu_job_launcher_composes():
    launcher, _ = _launcher(["hydra/launcher=slurm_gpu", "hydra.launcher.partition=gpu"])
    assert (launcher["nodes"], launcher["tasks_per_node"], launcher["gpus_per_node"]) == (1, 1, 1)


def test_parallel_local_jobs_share_the_cores():
    from deepsight.sweep import job_threads

    assert job_threads(None, cores=2) is None and job_threads(1, cores=16) is None  # one job: torch's default
    assert job_threads(2, cores=2) == 1 and job_threads(4, cores=16) == 4 and job_threads(3, cores=16) == 5
    assert job_threads(8, cores=2) == 1  # never 0
    assert job_threads(-1, cores=16) == 1  # joblib's -1: a job per core
