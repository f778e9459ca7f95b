"""Structured configs: the dataclasses that consume a group are its schema, so YAML holds
only overrides and a bad override fails at compose time, naming the key."""

from __future__ import annotations

import pytest
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from deepsight.config import ConfigError
from deepsight.data.config import DataConfig
from deepsight.lit_module import OptimConfig
from deepsight.model.config import ActionTokenConfig
from deepsight.targets.dinov3 import DinoPretrainConfig, DinoV3EncoderConfig
from deepsight.targets.vqvae import VQVAEConfig
from tests.test_train import compose_train


@pytest.mark.parametrize("override,key", [
    ("optim.lr=fast", "optim.lr"), ("seed=abc", "seed"), ("optim.lrr=1e-3", "optim.lrr"),
    ("loss.traj_sigma=wide", "loss.traj_sigma"), ("world.frames=abc", "world.frames"),
    ("world.encoder.layers=deep", "world.encoder.layers"), ("world.encoder.pretrain.stepz=3", "world.encoder.pretrain.stepz"),
    ("data.stride=abc", "data.stride"), ("data.keyframe_gain=high", "data.keyframe_gain"), ("data.strid=3", "data.strid"),
    ("model.tiny_layers=deep", "model.tiny_layers"), ("model.cot=false", "model.cot"),
    ("cot.max_chars=abc", "cot.max_chars"), ("cot.chat.retries=many", "cot.chat.retries"), ("cot.enable=false", "cot.enable"),
])
def test_bad_overrides_fail_at_compose_time_naming_the_key(override, key):
    with pytest.raises(ConfigCompositionException, match=key.replace(".", r"\.")):
        compose_train([override])


def test_defaults_come_from_the_records_that_consume_them():
    cfg = compose_train([])
    assert cfg.optim.lr == OptimConfig.lr and list(cfg.optim.betas) == list(OptimConfig.betas)
    assert cfg.actions.cell == ActionTokenConfig.cell and cfg.actions.waypoints == ActionTokenConfig.waypoints
    enc = DinoV3EncoderConfig()
    assert cfg.world.encoder.hidden_size == enc.hidden_size and cfg.world.frames == 5
    assert cfg.world.encoder.pretrain.steps == DinoPretrainConfig.steps
    assert cfg.world.encoder.pretrain.clips == cfg.paths.clips  # the one value the YAML sets
    vae = compose_train(["world=vae"]).world
    assert vae.mode == "codes" and vae.encoder.codebook_size == VQVAEConfig().codebook_size
    assert set(compose_train(["world=none"]).world) == {"name", "mode"}


def test_the_data_group_is_the_record_training_reads():
    cfg = compose_train([])
    data = DataConfig.from_cfg(cfg.data)
    assert data == DataConfig(clips=cfg.paths.clips)  # conf/data/embedded.yaml sets nothing of its own
    b2d = DataConfig.from_cfg(compose_train(["data=bench2drive", "data.clips=/b2d"]).data)
    assert (b2d.name, b2d.clips, b2d.labels, b2d.collect_if_missing) == ("bench2drive", "/b2d", "future", False)
    assert b2d.cameras == data.cameras and b2d.stride == data.stride  # the rest from embedded
    with pytest.raises(ConfigError, match="data.labels='plan'"):
        DataConfig.from_cfg(compose_train(["data.labels=plan"]).data)


def test_the_cot_group_is_the_record_annotation_reads():
    from deepsight.cot import ChatConfig, CotConfig
    from deepsight.runinfo import run_config

    cfg = compose_train([])
    cot = CotConfig.from_dict(cfg.cot)
    # conf/cot/adaptive.yaml sets only the cache folder; the rest are CotConfig's defaults
    assert cot == CotConfig(cache_dir=cfg.paths.cache + "/cot") and cot.chat == ChatConfig()
    assert isinstance(cfg.cot.chat.timeout_s, float) and list(cfg.cot.chat.history_offsets) == [20, 10, 5]
    off = compose_train(["cot=off"])
    assert off.cot.enabled is False and off.cot.annotator == "scene"  # typed like adaptive, switched off
    # a disabled group's other keys change nothing: the run's identity holds only `enabled`
    assert run_config(off)["cot"] == {"enabled": False}
    assert run_config(compose_train(["cot=off", "cot.max_chars=10"])) == run_config(off)
    # records from before the schema (timeout_s: 60, an int) read as the same run
    old = run_config(cfg)
    legacy = {**OmegaConf.to_container(cfg, resolve=True)}
    legacy["cot"] = {**legacy["cot"], "chat": {**legacy["cot"]["chat"], "timeout_s": 60}}
    assert run_config(legacy) == old


def test_the_model_group_is_the_network_record_less_the_cot_switch():
    from dataclasses import fields

    from deepsight.model.config import ModelConfig, WorldSpec
    from deepsight.prepare import model_config

    cfg = compose_train([])
    # conf/model/tiny.yaml sets two keys; the rest are ModelConfig's defaults
    assert set(cfg.model) == {f.name for f in fields(ModelConfig)} - {"cot"}
    assert cfg.model.ego_far_route is True and cfg.model.tokenizer_cache == cfg.paths.cache + "/tokenizer"
    assert cfg.model.tiny_hidden == ModelConfig.tiny_hidden and cfg.model.cache_vision is True
    world = WorldSpec(mode="none")
    assert model_config(cfg, world).model.cot is True  # from cot.enabled, the one name of the switch
    assert model_config(compose_train(["cot=off"]), world).model.cot is False
    qwen = compose_train(["model=qwen2_5_vl_3b"]).model
    assert (qwen.backbone, qwen.cache_vision, qwen.ego_embedding) == ("qwen2_5_vl_3b", False, False)


@pytest.mark.parametrize("config", ["evaluate", "collect"])
def test_the_sim_group_is_the_world_record(config):
    """conf/sim starts from WorldConfig (sim_schema): defaults from the record, typed keys."""
    from dataclasses import asdict

    from deepsight.config import compose
    from deepsight.sim.world import WorldConfig

    sim = OmegaConf.to_container(compose(config).sim, resolve=True)
    assert sim == asdict(WorldConfig())
    assert compose(config, ["sim.blocked_s=30"]).sim.blocked_s == 30.0
    for override, key in (("sim.hz=fast", "sim.hz"), ("sim.blocked=3", "sim.blocked")):
        with pytest.raises(ConfigCompositionException, match=key.replace(".", r"\.")):
            compose(config, [override])
