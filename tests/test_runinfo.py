"""What a run is: the config minus what cannot change its result, hashed; a finished or
resumed run is used only under the config (and clips) that made it."""

from __future__ import annotations

import pytest
from omegaconf import OmegaConf

from deepsight.runinfo import RunConfigError, check_same_run, config_diff, config_hash, run_config
from tests.test_train import compose_train


def test_neutral_keys_and_moved_paths_keep_the_hash():
    base = compose_train(["+ablation=full"])
    same = compose_train(["+ablation=full", "name=other", "threads=1", "logger=csv", "paths.root=/elsewhere",
                          "trainer.enable_progress_bar=false", "data.num_workers=2", "overwrite=true"])
    assert config_hash(base) == config_hash(same)
    assert run_config(same)["world"]["cache_dir"] == "${paths.cache}/targets"  # not /elsewhere/data/cache/targets
    assert config_diff(base, same) == []


def test_what_changes_the_result_changes_the_hash():
    base = compose_train(["+ablation=full"])
    lr = compose_train(["+ablation=full", "optim.lr=1e-3"])
    assert config_hash(base) != config_hash(lr)
    assert config_diff(base, lr) == ["optim.lr: 0.0003 -> 0.001"]
    assert config_hash(base, data="abc") != config_hash(base, data="abd")  # other clips, another run
    # two paper rows with one config are one run
    assert config_hash(compose_train(["+ablation=baseline"])) == config_hash(compose_train(["+ablation=no_wm_no_cot"]))
    assert config_hash(compose_train(["+ablation=lambda_2"])) != config_hash(base)


def test_check_same_run_names_the_keys_and_allows_longer_resumes(tmp_path):
    cfg = compose_train(["+ablation=full"])
    record = {"config": OmegaConf.to_container(cfg, resolve=True), "data_fingerprint": "f1"}
    check_same_run(record, cfg, "f1", tmp_path)  # the same run: no error
    longer = compose_train(["+ablation=full", "trainer.max_steps=4000"])
    check_same_run(record, longer, "f1", tmp_path, resume=True)  # resuming may extend a run
    with pytest.raises(RunConfigError, match=r"cannot reuse it: trainer\.max_steps: 2000 -> 4000"):
        check_same_run(record, longer, "f1", tmp_path)
    with pytest.raises(RunConfigError, match=r"cannot resume it: optim\.lr: 0\.0003 -> 0\.001"):
        check_same_run(record, compose_train(["+ablation=full", "optim.lr=1e-3"]), "f1", tmp_path, resume=True)
    with pytest.raises(RunConfigError, match="clips: fingerprint f1 -> f2"):
        check_same_run(record, cfg, "f2", tmp_path)
    check_same_run({"config": record["config"]}, cfg, "f2", tmp_path)  # a record from before fingerprints
