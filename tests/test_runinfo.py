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
                          "trainer.enable_progress_bar=false", "data.num_workers=2", "overwrite=true",
                          "~callbacks.lr_monitor", "callbacks.checkpoint.save_top_k=2"])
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


def test_a_key_added_since_a_run_reads_as_its_old_value():
    """A record from before `world.start` existed is the run a config with start 0 makes
    (the behaviour then), not one with start 0.5; the world-less baseline gets no key."""
    full = OmegaConf.to_container(compose_train(["+ablation=full"]), resolve=True)
    old = {**full, "world": {k: v for k, v in full["world"].items() if k != "start"}}
    assert config_diff(old, full) == [] and config_hash(old) == config_hash(full)
    later = compose_train(["+ablation=full", "world.start=0.5", "world.frames=4"])
    assert "world.start: 0.0 -> 0.5" in config_diff(old, later)
    assert "start" not in run_config(compose_train(["+ablation=baseline"]))["world"]
    # one-frame rows predict a future frame (t + 0.5 s), the five-frame rows t + 0 .. 2 s
    assert compose_train(["+ablation=dino_one"]).world.start == 0.5 == compose_train(["+ablation=vae_one"]).world.start
    assert compose_train(["+ablation=vae_five"]).world.start == 0.0


def test_every_added_key_reads_as_todays_default_where_that_is_its_old_value():
    """For each `ADDED_KEYS` entry whose default today is the recorded old value, a record
    without the key is the run today's default config makes (same hash); a default that
    moved away from the old value is another run. One check for every line of the table."""
    import copy

    from deepsight.runinfo import ADDED_KEYS

    full = OmegaConf.to_container(compose_train(["+ablation=full"]), resolve=True)
    checked = 0
    for dotted, (value, _) in ADDED_KEYS.items():
        *parents, leaf = dotted.split(".")
        node = full
        for k in parents:
            node = node[k]
        old = copy.deepcopy(full)
        old_node = old
        for k in parents:
            old_node = old_node[k]
        del old_node[leaf]
        same = config_hash(old) == config_hash(full)
        assert same == (node[leaf] == value), f"{dotted}: default {node[leaf]!r}, old value {value!r}"
        checked += 1
    assert checked == len(ADDED_KEYS) and "loss.hazard_pos_weight" in ADDED_KEYS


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
