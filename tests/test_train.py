"""Training: every ablation composes; real runs on embedded-world clips write a checkpoint,
results.json and logs; loss terms follow their switches; resume continues the run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from lightning.pytorch.callbacks import ModelCheckpoint

from deepsight.runinfo import RunConfigError
from deepsight.train import train
from tests.conftest import CONF
from tests.test_golden import match_golden

ABLATIONS = sorted(p.stem for p in (CONF / "ablation").glob("*.yaml"))
# (world mode, frames, view, cot, lambda_world) each paper row must resolve to
EXPECTED = {
    "dino_one": ("features", 1, "bev", True, 1.0), "dino_five": ("features", 5, "bev", True, 1.0),
    "vae_one": ("codes", 1, "bev", True, 1.0), "vae_five": ("codes", 5, "bev", True, 1.0),
    "front_view": ("features", 5, "front", True, 1.0), "bev_view": ("features", 5, "bev", True, 1.0),
    "no_wm_no_cot": ("none", None, None, False, 1.0), "no_wm_cot": ("none", None, None, True, 1.0),
    "wm_no_cot": ("features", 5, "bev", False, 1.0), "full": ("features", 5, "bev", True, 1.0),
    "lambda_0_5": ("features", 5, "bev", True, 0.5), "lambda_1": ("features", 5, "bev", True, 1.0),
    "lambda_2": ("features", 5, "bev", True, 2.0), "baseline": ("none", None, None, False, 1.0),
    # tab:nuscenes_results' rows (data=nuscenes, 6 waypoints; tests/test_nuscenes.py)
    "nuscenes_vlm": ("none", None, None, False, 1.0), "nuscenes_fsdrive": ("codes", 5, "bev", False, 1.0),
    "nuscenes_full": ("features", 5, "bev", True, 1.0),
}
# A model and target encoders small enough for a few training steps in seconds.
TINY = [
    "model.tiny_hidden=64", "model.tiny_layers=2", "model.tiny_heads=4", "model.tiny_kv_heads=2",
    "model.tiny_intermediate=128", "model.tiny_vision_hidden=32", "model.tiny_vision_layers=2",
    "model.tiny_vision_heads=2", "model.tiny_vision_intermediate=64", "model.tiny_vocab=384",
    "model.image_height=56", "model.image_width=84", "data.batch_size=4", "data.stride=4",
    "data.max_val_samples=8", "data.val_fraction=0.5", "trainer.max_steps=4", "trainer.val_check_interval=2",
    "trainer.log_every_n_steps=1", "trainer.enable_progress_bar=false", "threads=1",
]
ENCODERS = {
    "dinov3": ["world.encoder.hidden_size=32", "world.encoder.layers=1", "world.encoder.heads=2",
               "world.encoder.pretrain.steps=3", "world.encoder.pretrain.batch=8",
               "world.encoder.pretrain.max_images=48", "world.encoder.pretrain.warmup_steps=1",
               "world.encoder.pretrain.freeze_last_layer_steps=1"],
    "vae": ["world.encoder.channels=16", "world.encoder.code_dim=8", "world.encoder.codebook_size=32",
            "world.encoder.pretrain.steps=3", "world.encoder.pretrain.batch=8",
            "world.encoder.pretrain.max_images=48", "world.encoder.pretrain.warmup_steps=1"],
    "none": [],
}


def compose_train(overrides: list[str]):
    GlobalHydra.instance().clear()
    with initialize_config_dir(str(CONF), version_base="1.3"):
        return compose("train", overrides=overrides)


@pytest.mark.parametrize("name", ABLATIONS)
def test_every_ablation_composes(name):
    assert set(ABLATIONS) == set(EXPECTED), "a paper row without an expectation (or the reverse)"
    cfg = compose_train([f"+ablation={name}"])
    mode, frames, view, cot, lam = EXPECTED[name]
    assert cfg.name == name
    assert cfg.world.mode == mode and bool(cfg.cot.enabled) == cot and cfg.loss.world == lam
    if frames is not None:
        assert cfg.world.frames == frames and cfg.world.view == view


def run(tmp_path: Path, clips: Path, ablation: str, *extra: str) -> dict:
    cfg = compose_train([f"+ablation={ablation}", f"paths.clips={clips}", f"paths.cache={tmp_path.parent / 'cache'}",
                         f"paths.runs={tmp_path}", "logger=csv", *TINY,
                         *ENCODERS[compose_train([f"+ablation={ablation}"]).world.name], *extra])
    return train(cfg, run_dir=tmp_path / ablation)


@pytest.mark.parametrize("ablation", ["vae_five", "full", "no_wm_no_cot"])
def test_train_writes_checkpoint_and_results(tmp_path, sim_clips, ablation):
    rec = run(tmp_path, sim_clips, ablation)
    out = tmp_path / ablation
    assert (out / "checkpoints" / "last.ckpt").is_file()
    hparams = out / "csv" / "hparams.yaml"  # the checkpoint holds the tokenizer record, not the loggers
    assert not hparams.is_file() or hparams.stat().st_size < 10_000
    saved = json.loads((out / "results.json").read_text())
    curves = saved["curves"]  # from the CSV log: the kept record draws its training curves
    assert [st for st, _ in curves["train/loss"]] == [0, 1, 2, 3]
    assert [st for st, _ in curves["val/l2_avg"]] == [1, 3, 4] and curves["val/l2_avg"][-1][1] == pytest.approx(
        saved["metrics"]["val/l2_avg"])
    assert saved["name"] == ablation and saved["global_step"] == 4 and saved["status"] == "finished"
    assert saved["git"]["commit"] and saved["config"]["world"]["mode"] == EXPECTED[ablation][0]
    m = rec["metrics"]
    # the loss terms appear and vanish with their switches
    assert ("val/loss_world" in m) == (EXPECTED[ablation][0] != "none")
    assert ("val/loss_cot" in m) == EXPECTED[ablation][3]
    assert m["val/samples"] > 0 and m["val/l2_avg"] >= 0 and "val/l2_cv_avg" in m
    for t in ("0.5s", "1s", "1.5s", "2s"):  # open-loop collision rates, both conventions
        assert 0.0 <= m[f"val/col_{t}"] <= 1.0 and (m[f"val/col_stp3_{t}"] != m[f"val/col_stp3_{t}"]
                                                     or 0.0 <= m[f"val/col_stp3_{t}"] <= 1.0)
    assert sum(saved["decode_failures"].values()) == m["val/decode_failures"]  # every failure has its reason
    assert saved["tokens_per_sample"]["world"] == {"vae_five": 5 * 64 + 2, "full": 5 * 17 + 2, "no_wm_no_cot": 0}[ablation]
    assert (out / "csv" / "metrics.csv").is_file()
    # the same seed gives the same figures (refactors keep behaviour: tests/test_golden.py)
    match_golden("train", ablation, {k: v for k, v in m.items() if k.startswith("val/")}, rel=1e-4)


def test_a_trained_vision_tower_soft_labels_and_keyframe_weights(tmp_path, sim_clips):
    """The recipe's options together: the tower trains (no feature cache, no frozen
    fingerprint), action tokens learn soft labels, samples carry keyframe weights."""
    import torch

    from deepsight.model.run import load_run

    rec = run(tmp_path, sim_clips, "no_wm_no_cot", "model.freeze_vision=false", "model.cache_vision=false",
              "loss.traj_sigma=1.0", "data.keyframe_gain=1.0")
    assert rec["config"]["loss"]["traj_sigma"] == 1.0
    kf = rec["data"]["sample_weights"]["keyframes"]
    assert kf["samples"] == rec["data"]["train_samples"] and kf["gain"] == 1.0
    assert 0 <= kf["keyframes"] <= kf["samples"]
    loaded = load_run(tmp_path / "no_wm_no_cot")  # the trained tower comes back with the run
    ckpt = tmp_path / "no_wm_no_cot" / "checkpoints" / "last.ckpt"
    state = torch.load(ckpt, weights_only=True)["state_dict"]
    assert loaded.inputs["vision_tower"] is None  # no frozen fingerprint to hold it to
    name = next(k for k in state if ".visual." in k and k.endswith("weight"))
    assert torch.equal(loaded.model.state_dict()[name.removeprefix("model.")], state[name])
    assert any(p.requires_grad for p in loaded.model.vlm.model.visual.parameters())


def test_resume_and_finished_runs(tmp_path, sim_clips):
    first = run(tmp_path, sim_clips, "no_wm_no_cot")
    again = run(tmp_path, sim_clips, "no_wm_no_cot")  # finished: not trained again
    assert again == json.loads(json.dumps(first))
    started = json.loads((tmp_path / "no_wm_no_cot" / "run.json").read_text())
    assert started["config_hash"] == first["config_hash"] and started["data_fingerprint"] == first["data_fingerprint"]
    # another config under the same name is refused before any work, and loses nothing
    with pytest.raises(RunConfigError, match=r"cannot reuse it: optim\.lr: 0\.0003 -> 0\.001"):
        run(tmp_path, sim_clips, "no_wm_no_cot", "optim.lr=1e-3")
    with pytest.raises(RunConfigError, match=r"cannot resume it: optim\.lr"):
        run(tmp_path, sim_clips, "no_wm_no_cot", "ckpt_path=last", "optim.lr=1e-3")
    assert json.loads((tmp_path / "no_wm_no_cot" / "results.json").read_text()) == again
    resumed = run(tmp_path, sim_clips, "no_wm_no_cot", "ckpt_path=last", "trainer.max_steps=6")
    assert resumed["start_step"] == 4 and resumed["global_step"] == 6
    assert resumed["resumed_from"].endswith("checkpoints/last.ckpt")
    csv_dir = tmp_path / "no_wm_no_cot" / "csv"  # the first attempt's log survives the resume
    assert (csv_dir / "metrics.1.csv").is_file() and (csv_dir / "metrics.csv").is_file()


def test_require_prepared_names_what_is_missing_and_the_command(tmp_path, sim_clips):
    """require_prepared=true makes nothing: a missing artifact is an error naming it and
    `python -m deepsight.prepare`; once prepared, the same training runs and makes nothing.
    Heads that read the front camera refuse a camera list that does not start with it."""
    from deepsight.cache import NotPreparedError
    from deepsight.config import ConfigError
    from deepsight.prepare import prepare

    def cfg(*extra: str):
        return compose_train(["+ablation=full", f"paths.clips={sim_clips}", f"paths.cache={tmp_path / 'cache'}",
                              f"paths.runs={tmp_path}", "logger=csv", *TINY, *ENCODERS["dinov3"], *extra])

    with pytest.raises(NotPreparedError, match=r"clips: .*nowhere holds none; run `python -m deepsight.prepare"):
        prepare(cfg("require_prepared=true", f"paths.clips={tmp_path / 'nowhere'}"))
    with pytest.raises(ConfigError, match=r"heads_read_front=true reads the first camera .* \['rgb_back'\]"):
        prepare(cfg("model.speed_head=true", "model.heads_read_front=true", "data.cameras=[rgb_back,rgb_front]"))
    with pytest.raises(NotPreparedError, match=r"CoT annotations \(scene\): .* not cached in .*deepsight.prepare"):
        train(cfg("require_prepared=true"), run_dir=tmp_path / "run")
    assert not (tmp_path / "run" / "checkpoints").exists()
    made = prepare(cfg())
    assert made.stats["vision_cache"] and made.stats["world_targets"] and made.keys
    rec = train(cfg("require_prepared=true"), run_dir=tmp_path / "run")
    assert rec["global_step"] == 4 and "computed 0" in rec["data"]["world_targets"]


def test_a_run_resumed_mid_epoch_equals_the_uninterrupted_run(tmp_path, sim_clips, recwarn):
    """The checkpoint holds the epoch's sampler state (DeepSightDataModule.state_dict): a
    run stopped after 3 steps and resumed to 5 sees the same batches as one run of 5."""
    small = ["data.batch_size=2", "trainer.val_check_interval=3"]
    whole = run(tmp_path / "whole", sim_clips, "no_wm_no_cot", *small, "trainer.max_steps=5")
    per_epoch = whole["data"]["train_samples"] // 2
    assert 3 % per_epoch and per_epoch > 3, per_epoch  # step 3 is inside the first epoch
    run(tmp_path / "split", sim_clips, "no_wm_no_cot", *small, "trainer.max_steps=3")
    resumed = run(tmp_path / "split", sim_clips, "no_wm_no_cot", *small, "trainer.max_steps=5", "ckpt_path=last")
    assert resumed["start_step"] == 3 and resumed["global_step"] == 5
    assert not [w for w in recwarn if "not resumable" in str(w.message)]
    losses = {k: v for k, v in whole["metrics"].items() if k.startswith("val/loss")}
    assert losses and {k: resumed["metrics"][k] for k in losses} == pytest.approx(losses, rel=1e-6)


def test_wandb_offline_run_dir(tmp_path, sim_clips, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    rec = run(tmp_path, sim_clips, "no_wm_no_cot", "logger=default")
    runs = list((tmp_path / "no_wm_no_cot" / "wandb").glob("offline-run-*"))
    assert len(runs) == 1 and rec["wandb_dir"] and any(runs[0].glob("*.wandb"))


@pytest.mark.slow
@pytest.mark.parametrize("ablation", ABLATIONS)
def test_every_ablation_trains_a_few_steps(tmp_path, sim_clips, ablation):
    rec = run(tmp_path, sim_clips, ablation)
    assert rec["global_step"] == 4 and (tmp_path / ablation / "checkpoints" / "last.ckpt").is_file()
    assert ("val/loss_world" in rec["metrics"]) == (EXPECTED[ablation][0] != "none")


@pytest.mark.parametrize("trainer", ["gpu", "ddp", "fsdp"])
def test_gpu_trainers_compose_and_fsdp_wraps_qwen_layers(trainer):
    from lightning.pytorch.strategies import FSDPStrategy
    from omegaconf import OmegaConf

    from deepsight.train import build_strategy

    cfg = compose_train([f"trainer={trainer}", "model=qwen2_5_vl_3b"])
    assert cfg.trainer.precision == "bf16-mixed" and cfg.model.gradient_checkpointing
    kwargs = build_strategy(OmegaConf.to_container(cfg.trainer, resolve=True))
    assert "fsdp_wrap" not in kwargs
    if trainer == "fsdp":
        assert isinstance(kwargs["strategy"], FSDPStrategy)
        names = {c.__name__ for c in kwargs["strategy"].kwargs["auto_wrap_policy"]._module_classes}
        assert names == {"Qwen2_5_VLDecoderLayer", "Qwen2_5_VLVisionBlock"}


def test_cli_multirun_sweeps_rows_and_seeds(tmp_path, sim_clips):
    """`python -m deepsight.train -m ...` as a user runs a sweep (a glob over conf/ablation
    as in sweeps/README.md): one job per (row, seed),
    each in runs/train/<row>/seed<seed>/ with its results.json."""
    import subprocess
    import sys

    args = [sys.executable, "-m", "deepsight.train", "-m", "+ablation=glob([no_wm_no_cot,base*])", "seed=0,1",
            f"paths.clips={sim_clips}", f"paths.cache={tmp_path / 'cache'}", f"paths.runs={tmp_path}",
            "logger=csv", *TINY, "trainer.max_steps=2"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    recs = {p.parent.parent.name + "/" + p.parent.name: json.loads(p.read_text())
            for p in (tmp_path / "train").glob("*/seed*/results.json")}
    assert sorted(recs) == ["baseline/seed0", "baseline/seed1", "no_wm_no_cot/seed0", "no_wm_no_cot/seed1"]
    assert {r["seed"] for r in recs.values()} == {0, 1} and all(r["global_step"] == 2 for r in recs.values())
    assert recs["baseline/seed0"]["hydra"]["choices"]["ablation"] == "baseline"


class EveryCheckpoint(ModelCheckpoint):
    """A user's own checkpoint callback (test_loggers_and_callbacks_are_built_from_their_groups)."""


def test_loggers_and_callbacks_are_built_from_their_groups(tmp_path):
    """conf/logger and conf/callbacks: `_target_` nodes, instantiated into the run folder."""
    from lightning.pytorch.callbacks import (
        EarlyStopping,
        LearningRateMonitor,
        ModelCheckpoint,
        TQDMProgressBar,
    )
    from lightning.pytorch.loggers import CSVLogger

    from deepsight.train import build_callbacks, build_loggers

    cfg = compose_train(["+ablation=full"])
    quiet = build_callbacks(cfg.callbacks, tmp_path, progress_bar=False)
    assert [type(c) for c in quiet] == [ModelCheckpoint, LearningRateMonitor]
    assert Path(quiet[0].dirpath) == tmp_path / "checkpoints" and quiet[0].monitor == "val/l2_avg"
    assert TQDMProgressBar in {type(c) for c in build_callbacks(cfg.callbacks, tmp_path, progress_bar=True)}
    more = compose_train(["~callbacks.lr_monitor", "callbacks.checkpoint.dirpath=" + str(tmp_path / "elsewhere"),
                          "+callbacks.early={_target_: lightning.pytorch.callbacks.EarlyStopping, monitor: val/l2_avg}"])
    built = build_callbacks(more.callbacks, tmp_path, progress_bar=False)
    assert [type(c) for c in built] == [ModelCheckpoint, EarlyStopping]
    assert Path(built[0].dirpath) == tmp_path / "elsewhere"  # a dirpath set in the config is kept
    # chosen by type, not by name: a checkpoint subclass under any key also writes into the run
    mine = compose_train(["~callbacks.checkpoint", "+callbacks.mine={_target_: tests.test_train.EveryCheckpoint}"])
    built = build_callbacks(mine.callbacks, tmp_path, progress_bar=False)
    assert isinstance(built[-1], EveryCheckpoint) and Path(built[-1].dirpath) == tmp_path / "checkpoints"
    csv_only = compose_train(["logger=csv"])
    assert csv_only.logger.wandb is None and cfg.logger.wandb.mode in ("offline", "online", "disabled")
    loggers = build_loggers(csv_only.logger, tmp_path, "x-seed0", {})
    assert [type(lg) for lg in loggers] == [CSVLogger] and Path(loggers[0].log_dir) == tmp_path / "csv"
    with pytest.raises(Exception, match="callbacks.nope"):
        compose_train(["callbacks.nope.monitor=x"])


@pytest.mark.slow
def test_two_process_ddp_validates_the_whole_set_as_one_process(tmp_path, sim_clips):
    """trainer=ddp on CPU (gloo), launched as a user launches it (Lightning re-runs the
    command for rank 1): with lr 0 both runs hold the same model, and the validation
    figures, gathered across ranks by torchmetrics, equal one process's over the same
    samples (rank 0's half alone would differ); only rank 0 writes the run's records."""
    import os
    import subprocess
    import sys

    common = [sys.executable, "-m", "deepsight.train", "+ablation=no_wm_no_cot", f"paths.clips={sim_clips}",
              f"paths.cache={tmp_path / 'cache'}", f"paths.runs={tmp_path}", "logger=csv", *TINY,
              "data.max_val_samples=8", "trainer.max_steps=1", "trainer.val_check_interval=1", "optim.lr=0"]
    ddp = ["trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2", "trainer.precision=32-true"]
    for name, extra in (("one", []), ("two", ddp)):
        done = subprocess.run([*common, f"name={name}", *extra], capture_output=True, text=True, timeout=900,
                              env={**os.environ, "WANDB_MODE": "disabled"})
        assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    one, two = (json.loads((tmp_path / "train" / n / "seed0" / "results.json").read_text())["metrics"]
                for n in ("one", "two"))
    assert one["val/samples"] == two["val/samples"] == 8
    for k, v in one.items():
        if k.startswith("val/") and v == v:  # NaN: a rate with no step left to count
            assert two[k] == pytest.approx(v, rel=1e-5, abs=1e-6), k


def test_a_broken_metrics_log_costs_the_run_only_its_curves(tmp_path):
    from deepsight.train import training_curves

    csv = tmp_path / "metrics.csv"
    csv.write_text("step,train/loss\n0,1.5\n1,1.2\n")
    assert training_curves(csv) == {"train/loss": [[0, 1.5], [1, 1.2]]}
    csv.write_bytes(b"step,train/loss\n0,\"unterminated\n")
    assert str(csv) in training_curves(csv)["error"]  # named in the record, not raised after the fit
    assert training_curves(tmp_path / "none.csv") == {}
