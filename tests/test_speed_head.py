"""The target-speed head (model.speed_head): its label, its loss, its prediction, and how
the agent drives by it (agent.speed)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from deepsight.drive.agent import head_quantile, retime
from deepsight.geometry import plan_speed
from deepsight.model.config import ConfigError, LossWeights
from deepsight.model.deepsight import two_hot
from tests.test_model_common import make_sample, tiny_model


def test_plan_speed_is_one_formula_for_torch_batches_and_numpy_plans():
    rng = np.random.default_rng(0)
    plans = rng.uniform(-5, 20, (6, 4, 2)).astype(np.float32)
    got = plan_speed(torch.from_numpy(plans), 0.5).numpy()  # the head's labels, batched
    pts = np.concatenate([np.zeros((6, 1, 2)), plans], 1)
    want = np.linalg.norm(np.diff(pts, axis=1), axis=-1).mean(1) / 0.5
    assert got == pytest.approx(want, rel=1e-5)
    assert [float(plan_speed(p, 0.5)) for p in plans] == pytest.approx(want, rel=1e-5)  # the follower's


@pytest.mark.parametrize("v", [0.0, 0.3, 3.0, 7.75, 24.0, 30.0])
def test_two_hot_keeps_the_speed_as_its_expectation(v):
    q = two_hot(torch.tensor([v]), 24)[0]
    assert q.sum() == pytest.approx(1.0)
    assert float(q @ torch.arange(25.0)) == pytest.approx(min(v, 24.0), abs=1e-5)
    assert int((q > 0).sum()) <= 2


def test_speed_head_adds_its_loss_and_predicts_an_expected_speed(tmp_path):
    torch.manual_seed(0)
    model = tiny_model(tmp_path, world="none", cot=True, speed_head=True, speed_max=12,
                       loss=LossWeights(speed=0.5))
    proc = model.make_processor()
    samples = [make_sample(i, model.cfg) for i in range(3)]
    b = proc(samples)
    out = model(b)
    assert set(out.losses) == {"traj", "cot", "speed"}
    assert out.speed_logits.shape == (3, 13)
    assert torch.allclose(out.loss, out.losses["traj"] + out.losses["cot"] + 0.5 * out.losses["speed"])
    # the head reads the prompt's last token: the same hidden state in the forward pass
    # (targets appended) and in predict (prompt only), so its speed is the forward's expectation
    model.eval()
    preds = model.predict(proc(samples, targets=False))
    with torch.no_grad():
        p = model(b).speed_logits.softmax(-1)
    expect = (p @ torch.arange(13.0)).tolist()
    assert [q.speed for q in preds] == pytest.approx(expect, abs=1e-4)
    for q, row in zip(preds, p, strict=True):  # and carries the distribution the mean came from
        assert q.speed_probs == pytest.approx(row.tolist(), abs=1e-5) and len(q.speed_probs) == 13
    # and it learns: a few steps on one batch move the expectation towards the labels
    label = plan_speed(b.waypoints, 0.5)
    model.train()
    opt = torch.optim.AdamW(model.speed_head.parameters(), lr=0.05)
    for _ in range(60):
        opt.zero_grad()
        o = model(b)
        o.losses["speed"].backward()
        opt.step()
    model.eval()
    after = torch.tensor([q.speed for q in model.predict(proc(samples, targets=False))])
    assert (after - label).abs().mean() < 0.5 * (torch.tensor(expect) - label).abs().mean()


def test_without_the_head_predictions_carry_no_speed(tmp_path):
    model = tiny_model(tmp_path, world="none", cot=False).eval()
    assert not hasattr(model, "speed_head")
    preds = model.predict(model.make_processor()([make_sample(0, model.cfg)], targets=False))
    assert preds[0].speed is None


def test_retime_drives_the_plans_path_at_the_given_speed():
    plan = np.array([[2.0, 0.0], [4.0, 0.0], [4.0, 2.0], [4.0, 4.0]])  # 4 m ahead, then 4 m right
    out = retime(plan, 6.0, 0.5)  # 3 m per step: 3, 6, 9, 12 m along the path
    assert out == pytest.approx(np.array([[3.0, 0.0], [4.0, 2.0], [4.0, 5.0], [4.0, 8.0]]))
    straight = retime(np.array([[1.0, 1.0], [2.0, 2.0], [2.5, 2.5], [2.5, 2.5]]), 6.0, 0.5)
    assert float(plan_speed(straight, 0.5)) == pytest.approx(6.0)  # extrapolated past the plan's end
    assert retime(plan, 0.0, 0.5) == pytest.approx(np.zeros((4, 2)))  # the head brakes: the plan holds
    assert retime(np.zeros((4, 2)), 2.0, 0.5) == pytest.approx(np.array([[1.0, 0], [2, 0], [3, 0], [4, 0]]))


def test_head_quantile_reads_the_speed_below_which_the_head_puts_that_probability():
    two_hot_5_3 = [0.0] * 5 + [0.7, 0.3] + [0.0] * 3  # the label 5.3 m/s, as two_hot writes it
    assert head_quantile(two_hot_5_3, 0.5) == pytest.approx(4.5 + 0.5 / 0.7)  # ~5.21, near the mean
    torn = [0.4, 0, 0, 0, 0, 0, 0, 0, 0.6]  # stop (0.4) or go on at 8 m/s (0.6): mean 4.8, neither
    assert head_quantile(torn, 0.3) == pytest.approx(0.25)  # a cautious readout brakes
    assert head_quantile(torn, 0.05) == 0.0  # (clamped at 0 m/s)
    assert head_quantile(torn, 0.5) == pytest.approx(7.5 + 0.1 / 0.6)  # the median goes on
    assert head_quantile([2.0, 2.0], 0.5) == pytest.approx(0.5)  # unnormalised masses are normalised
    quantiles = [head_quantile(torn, q) for q in (0.1, 0.45, 0.7, 0.95)]
    assert quantiles == sorted(quantiles)
    assert head_quantile([1 / 3] * 3, 1 - 1e-12) == pytest.approx(2.5)  # rounding never runs past the last bin


def flag_head_run(tmp_path, head: str, flags, loss: LossWeights):
    """A tiny model with one flag head (deepsight.model.processor.FLAG_HEADS): a batch
    without the head's key is refused, naming it; then (model, batch, output) on `flags`."""
    from deepsight.model.processor import FLAG_HEADS, SampleError

    switch, key = FLAG_HEADS[head]
    torch.manual_seed(0)
    model = tiny_model(tmp_path, world="none", cot=False, loss=loss, **{switch: True})
    proc = model.make_processor()
    samples = [make_sample(i, model.cfg) for i in range(len(flags))]
    with pytest.raises(SampleError, match=f"key '{key}' missing"):
        proc(samples)
    batch = proc([{**s, key: f} for s, f in zip(samples, flags, strict=True)])
    return model, batch, model(batch)


def test_hazard_head_adds_its_loss_and_needs_its_labels(tmp_path):
    flags = [np.array([1, 0], np.float32), np.array([0, 1], np.float32), np.array([0, 0], np.float32)]
    model, b, out = flag_head_run(tmp_path, "hazard", flags, LossWeights(hazard=2.0))
    assert set(out.losses) == {"traj", "hazard"}
    assert torch.allclose(out.loss, out.losses["traj"] + 2.0 * out.losses["hazard"])
    # the loss is BCE of the head's logits against the flags
    assert out.hazard_logits.shape == (3, 2)
    want = torch.nn.functional.binary_cross_entropy_with_logits(out.hazard_logits, torch.from_numpy(np.stack(flags)))
    assert float(out.losses["hazard"]) == pytest.approx(float(want))
    # loss.hazard_pos_weight weighs each flag's positives: here the rare red light's 5x
    other = tiny_model(tmp_path, world="none", cot=False, hazard_head=True,
                       loss=LossWeights(hazard=2.0, hazard_pos_weight=[1.0, 5.0]))
    other.load_state_dict(model.state_dict())  # the same weights: the pos_weight is no parameter
    weighted = other(b)
    logits, y = weighted.hazard_logits, torch.from_numpy(np.stack(flags))
    per = torch.nn.functional.binary_cross_entropy_with_logits(logits, y, reduction="none")  # [3, 2]
    manual = (per * torch.where(y > 0, torch.tensor([1.0, 5.0]), torch.ones(2))).mean()
    assert float(weighted.losses["hazard"]) == pytest.approx(float(manual), rel=1e-5)
    assert float(weighted.losses["hazard"]) > float(out.losses["hazard"])
    with pytest.raises(ConfigError, match=r"loss.hazard_pos_weight=\[1.0\]: must be two weights > 0"):
        LossWeights(hazard_pos_weight=[1.0])
    with pytest.raises(ConfigError, match="hazard_pos_weight"):
        LossWeights(hazard_pos_weight=[1.0, 0.0])
    # predict's probabilities undo the weighting: log w off each logit (w = 1: the plain sigmoid)
    plain, corrected = model.eval().predict(b), other.eval().predict(b)
    for p, q, lg in zip(plain, corrected, out.hazard_logits.detach(), strict=True):
        assert p.hazards == pytest.approx(torch.sigmoid(lg).tolist(), abs=1e-5)
        assert q.hazards == pytest.approx(torch.sigmoid(lg - torch.tensor([0.0, math.log(5.0)])).tolist(), abs=1e-5)


def test_samples_carry_the_annotations_hazard_flags(sim_clips):
    from deepsight.data.clips import find_clips
    from deepsight.data.samples import SampleBuilder, SampleKey
    from deepsight.data.scene_facts import HAZARD_AHEAD_M, LIGHT_AHEAD_M, agent_ahead, red_light

    clips = find_clips(sim_clips).clips
    b = SampleBuilder(clips, ["rgb_front"], load_images=False, hazards=True, pad_history=True)
    seen = set()
    for c in range(len(clips)):
        for f in range(0, 60, 5):
            s = b(SampleKey(c, f))
            want = [agent_ahead(clips[c], f, HAZARD_AHEAD_M), red_light(clips[c], f, LIGHT_AHEAD_M) is True]
            assert s["hazards"].tolist() == [float(w) for w in want]
            seen.add(tuple(want))
    assert "hazards" not in SampleBuilder(clips, ["rgb_front"], load_images=False, pad_history=True)(SampleKey(0, 10))
    assert seen  # (the fixture's two short routes show no hazard: the flags' values are checked below)


class _Anno:
    def __init__(self, boxes: list[dict]):
        self.boxes = boxes

    def anno(self, frame: int) -> dict:
        return {"bounding_boxes": self.boxes}


@pytest.mark.parametrize("other,want", [
    ({"class": "vehicle", "location": [10.0, 0.5, 0]}, [1.0, 0.0]),  # in the lane, 10 m ahead
    ({"class": "vehicle", "location": [20.0, 0.0, 0]}, [0.0, 0.0]),  # beyond 15 m
    ({"class": "walker", "location": [8.0, 3.0, 0]}, [0.0, 0.0]),  # beside the lane
    ({"class": "traffic_light", "location": [20.0, 0, 0], "affects_ego": True, "distance": 20.0, "state": "red"},
     [0.0, 1.0]),
    ({"class": "traffic_light", "location": [20.0, 0, 0], "affects_ego": True, "distance": 20.0, "state": "green"},
     [0.0, 0.0]),
])
def test_hazard_flags_from_boxes(other, want):
    from deepsight.data.scene_facts import hazards

    ego = {"class": "ego_vehicle", "location": [0.0, 0.0, 0.0], "rotation": [0.0, 0.0, 0.0]}
    assert hazards(_Anno([ego, other]), 0).tolist() == want


def test_hazard_headway_reaches_as_far_as_the_ego_drives_in_that_time(sim_clips):
    """data.hazard_headway_s: the agent-ahead range is speed x headway, never under 15 m."""
    from deepsight.data.clips import find_clips
    from deepsight.data.config import ConfigError, DataConfig
    from deepsight.data.samples import SampleBuilder, SampleKey
    from deepsight.data.scene_facts import HAZARD_AHEAD_M, agent_ahead, hazard_range, hazards

    class Moving(_Anno):
        def __init__(self, boxes: list[dict], speed: float):
            super().__init__(boxes)
            self.speed = speed

        def anno(self, frame: int) -> dict:
            return {"bounding_boxes": self.boxes, "speed": self.speed}

    assert hazard_range(8.0, 3.0) == pytest.approx(24.0) and hazard_range(2.0, 3.0) == HAZARD_AHEAD_M
    assert hazard_range(8.0, 0.0) == HAZARD_AHEAD_M and hazard_range(-1.0, 3.0) == HAZARD_AHEAD_M
    ego = {"class": "ego_vehicle", "location": [0.0, 0.0, 0.0], "rotation": [0.0, 0.0, 0.0]}
    car_20m = {"class": "vehicle", "location": [20.0, 0.0, 0.0]}
    assert hazards(Moving([ego, car_20m], 8.0), 0).tolist() == [0.0, 0.0]  # off: 15 m
    assert hazards(Moving([ego, car_20m], 8.0), 0, headway_s=3.0).tolist() == [1.0, 0.0]  # 24 m at 8 m/s
    assert hazards(Moving([ego, car_20m], 4.0), 0, headway_s=3.0).tolist() == [0.0, 0.0]  # 15 m at 4 m/s
    # the samples carry the same label, from each frame's recorded speed
    clips = find_clips(sim_clips).clips
    b = SampleBuilder(clips, ["rgb_front"], load_images=False, hazards=True, pad_history=True, hazard_headway_s=3.0)
    for f in range(0, 60, 5):
        ahead = hazard_range(float(clips[0].anno(f)["speed"]), 3.0)
        assert b(SampleKey(0, f))["hazards"][0] == float(agent_ahead(clips[0], f, ahead))
    with pytest.raises(ValueError, match="data.hazard_headway_s=-1"):
        SampleBuilder(clips, ["rgb_front"], hazard_headway_s=-1.0)
    with pytest.raises(ConfigError, match="data.hazard_headway_s must be >= 0"):
        DataConfig.from_cfg({"hazard_headway_s": -1.0})


def test_hazard_validation_scores_balanced_accuracy_per_flag():
    from deepsight.metrics.validation import HazardValidation

    m = HazardValidation(("agent_ahead", "red_light"))
    # agent: positives caught 1 of 2, negatives 2 of 2 -> 0.75; light: no positive -> nan
    m.update(torch.tensor([[2.0, -1.0], [-0.5, 1.0]]), torch.tensor([[1.0, 0.0], [1.0, 0.0]]))
    m.update(torch.tensor([[-3.0, -2.0], [-0.1, -4.0]]), torch.tensor([[0.0, 0.0], [0.0, 0.0]]))
    got = m.compute()
    assert got["agent_ahead"] == pytest.approx(0.75)
    assert np.isnan(got["red_light"])
    m.reset()
    m.update(torch.tensor([[1.0, 1.0], [-1.0, -1.0]]), torch.tensor([[1.0, 1.0], [0.0, 0.0]]))
    assert m.compute() == {"agent_ahead": 1.0, "red_light": 1.0}


def test_scene_head_learns_the_annotations_cues_and_the_experts_braking_decision(tmp_path, sim_clips):
    """model.scene_head: one BCE logit per scene cue and one for should_brake, read from the
    annotation (a clip without scene labels is an error naming the file and the keys)."""
    import gzip
    import json
    import shutil

    from deepsight.conventions import CUES, SCENE_FLAGS
    from deepsight.data.clips import ClipError, find_clips
    from deepsight.data.samples import SampleBuilder, SampleKey
    from deepsight.data.scene_facts import scene_flags

    clips = find_clips(sim_clips).clips
    b = SampleBuilder(clips, ["rgb_front"], load_images=False, scene=True, pad_history=True)
    seen = np.zeros(len(SCENE_FLAGS))
    for c in range(len(clips)):
        for f in range(0, 60, 5):
            flags = b(SampleKey(c, f))["scene"]
            a = clips[c].anno(f)
            assert flags.tolist() == [float(x in a["scene_labels"]["cues"]) for x in CUES] + [float(a["should_brake"])]
            seen += flags
    assert seen.sum() > 0  # the fixture's routes show some cue, so the labels are not all zero

    class _A:
        def __init__(self, anno):
            self.a = anno

        def anno(self, frame):
            return self.a

    got = scene_flags(_A({"scene_labels": {"cues": ["walker_crossing", "junction"]}, "should_brake": 1}), 0)
    assert [SCENE_FLAGS[i] for i in np.flatnonzero(got)] == ["walker_crossing", "junction", "should_brake"]
    with pytest.raises(KeyError, match="'flying_saucer'"):
        scene_flags(_A({"scene_labels": {"cues": ["flying_saucer"]}, "should_brake": 0}), 0)
    # a clip whose annotation lacks the scene labels: the error names the file
    bad = tmp_path / "clips"
    shutil.copytree(clips[0].path, bad / clips[0].path.name)
    anno = bad / clips[0].path.name / "anno" / "00010.json.gz"
    rec = json.loads(gzip.open(anno).read())
    del rec["scene_labels"]
    anno.write_bytes(gzip.compress(json.dumps(rec).encode()))
    with pytest.raises(ClipError, match=r"anno/00010.json.gz: 'scene_labels'.*scene head"):
        SampleBuilder(find_clips(bad).clips, ["rgb_front"], load_images=False, scene=True, pad_history=True)(
            SampleKey(0, 10))

    y = np.zeros((3, len(SCENE_FLAGS)), np.float32)
    y[0, -1] = y[1, 0] = 1.0
    _, _, out = flag_head_run(tmp_path, "scene", y, LossWeights(scene=0.5))
    assert set(out.losses) == {"traj", "scene"} and out.scene_logits.shape == (3, len(SCENE_FLAGS))
    want = torch.nn.functional.binary_cross_entropy_with_logits(out.scene_logits, torch.from_numpy(y))
    assert float(out.losses["scene"]) == pytest.approx(float(want))
    assert torch.allclose(out.loss, out.losses["traj"] + 0.5 * out.losses["scene"])


def test_heads_read_front_see_the_first_image_and_never_the_ego_text(tmp_path):
    """model.heads_read_front: the flag heads read the first image's tokens, which causal
    attention keeps blind to the ego text (the same logits at another speed, other logits for
    another front image), the speed head reads them beside the last state, and predict's
    readouts are the training pass's."""
    flags = [np.array([1, 0], np.float32), np.array([0, 1], np.float32)]
    model, b, out = flag_head_run(tmp_path, "hazard", flags, LossWeights())
    shown = tiny_model(tmp_path, world="none", cot=False, hazard_head=True, speed_head=True, heads_read_front=True)
    T, H = shown.front_tokens, shown.vlm.config.text_config.hidden_size
    assert T == 4 and shown.hazard_head.in_features == T * H and shown.speed_head.in_features == H + T * H
    proc = shown.make_processor()
    samples = [{**make_sample(i, shown.cfg), "hazards": f} for i, f in enumerate(flags)]
    base = shown(proc(samples))
    faster = shown(proc([{**s, "speed": s["speed"] + 5.0} for s in samples]))
    assert torch.equal(base.hazard_logits, faster.hazard_logits)  # blind to the ego text
    assert not torch.allclose(base.speed_logits, faster.speed_logits)  # the speed head reads it too
    other = [{**s, "images": np.ascontiguousarray(s["images"][::-1])} for s in samples]  # another first image
    assert not torch.allclose(base.hazard_logits, shown(proc(other)).hazard_logits)
    # heads on the last state (the default) do see the ego text
    plain = model(proc([{**s, "speed": s["speed"] + 5.0} for s in samples]))
    assert not torch.allclose(out.hazard_logits, plain.hazard_logits)
    with pytest.raises(ConfigError, match="heads_read_front=true changes what the heads read, and no head is on"):
        tiny_model(tmp_path, world="none", cot=False, heads_read_front=True)
    # predict reads the same inputs as training
    preds = shown.eval().predict(proc(samples, targets=False))
    assert np.array([p.hazards for p in preds]) == pytest.approx(base.hazard_logits.sigmoid().detach().numpy(), abs=1e-4)
    v = base.speed_logits.softmax(-1) @ torch.arange(base.speed_logits.shape[1], dtype=torch.float32)
    assert [p.speed for p in preds] == pytest.approx(v.detach().tolist(), abs=1e-3)


def test_residual_speed_head_learns_the_change_and_reads_out_absolute_speeds(tmp_path):
    """model.speed_residual: the label is the plan's mean speed minus the ego's, over change
    bins -speed_max .. speed_max; predict adds the expected change to the ego's speed and
    maps the distribution onto the speed bins 0 .. speed_max."""
    torch.manual_seed(0)
    model = tiny_model(tmp_path, world="none", cot=False, speed_head=True, speed_max=12, speed_residual=True)
    assert model.speed_head.out_features == 25
    proc = model.make_processor()
    samples = [{**make_sample(i, model.cfg), "speed": v} for i, v in enumerate([0.0, 4.5, 11.0])]
    b = proc(samples)
    label = plan_speed(b.waypoints.float(), 0.5)
    out = model(b)
    q = two_hot(label - b.speed + 12, 24)  # the change, in bins shifted by speed_max
    want = -(q * out.speed_logits.log_softmax(-1)).sum(-1).mean()
    assert float(out.losses["speed"]) == pytest.approx(float(want), rel=1e-5)
    model.eval()
    preds = model.predict(proc(samples, targets=False))
    with torch.no_grad():
        p = model(b).speed_logits.softmax(-1)
    change = p @ torch.arange(-12.0, 13.0)  # [B] the expected changes
    assert not torch.allclose(change, torch.zeros(3))
    for pred, v, row in zip(preds, b.speed.tolist(), p, strict=True):
        assert len(pred.speed_probs) == 13 and sum(pred.speed_probs) == pytest.approx(1.0, abs=1e-5)
        # the readout is the ego's speed plus the change, clamped to 0 .. speed_max
        clamped = float(row @ (v + torch.arange(-12.0, 13.0)).clamp(0, 12))
        assert pred.speed == pytest.approx(clamped, abs=1e-4)
        assert float(np.dot(pred.speed_probs, np.arange(13))) == pytest.approx(pred.speed, abs=1e-4)
    # a head that always asks "no change" drives at the ego's speed whatever it is
    with torch.no_grad():
        model.speed_head.weight.zero_()
        model.speed_head.bias.fill_(-30.0)
        model.speed_head.bias[12] = 30.0
    assert [p.speed for p in model.predict(proc(samples, targets=False))] == pytest.approx([0.0, 4.5, 11.0], abs=1e-3)
    with pytest.raises(ConfigError, match="speed_residual=true changes the speed head's label, and it is off"):
        tiny_model(tmp_path, world="none", cot=False, speed_residual=True)
    with pytest.raises(ConfigError, match="model.ego_motion=false hides"):
        tiny_model(tmp_path, world="none", cot=False, speed_head=True, speed_residual=True, ego_motion=False)
