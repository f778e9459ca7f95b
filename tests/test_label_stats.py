"""deepsight.data.label_stats: what the trajectory labels ask of a policy."""

import json

import numpy as np
import pytest

from deepsight.data.clips import ClipError, find_clips
from deepsight.data.label_stats import (
    agents_close,
    clip_source,
    label_counts,
    label_table,
    main,
    summarise,
)
from deepsight.data.samples import SampleKey
from tests.clip_fixture import write_clip


def test_label_counts_classifies_brake_turn_and_pull_away():
    t = np.arange(1, 5)[:, None] * 0.5
    cv = np.concatenate([t * 10.0, 0 * t], axis=1)  # 10 m/s straight: endpoint 20 m
    speed = np.array([10.0, 10.0, 10.0, 10.0, 0.0, 0.0])
    wp = np.stack([cv, cv * [0.7, 1], cv * [0.4, 1], cv + [0, 1.5],
                   np.zeros((4, 2)), np.concatenate([t * 2, 0 * t], axis=1) + [1.5, 0]])
    c = label_counts(speed, wp)
    assert c == {"samples": 6, "moving": 4, "brake": 2, "hard_brake": 1, "turn": 1, "swerve": 0, "rest": 2,
                 "pull_away": 1, "fast": 4, "close": 0, "close_brake": 0}
    # an agent within the headway makes a fast sample close; at rest it counts nothing
    near = np.array([True, True, False, False, True, False])
    assert [label_counts(speed, wp, ahead=near)[k] for k in ("close", "close_brake")] == [2, 1]
    # the turn is a swerve only where the route runs straight on (far point ahead), not at a junction turn
    ahead = np.tile([50.0, 3.5], (6, 1))
    assert label_counts(speed, wp, far=ahead)["swerve"] == 1
    assert label_counts(speed, wp, far=np.where(np.arange(6)[:, None] == 3, [30.0, -30.0], ahead))["swerve"] == 0


def test_label_table_groups_by_source_and_scenario(tmp_path):
    write_clip(tmp_path, "ParkedObstacle_Embedded_Route1_Weather0", frames=60, yaw_rate=0.0)
    arc = write_clip(tmp_path, "ParkedObstacle_Embedded_Route2_Weather0", frames=60, yaw_rate=0.3)
    meta = json.loads((arc / "meta.json").read_text())
    (arc / "meta.json").write_text(json.dumps({**meta, "driver": {"run": "runs/train/x/seed0"}}))
    clips = find_clips(tmp_path).clips
    assert [clip_source(c) for c in clips] == ["clean", "dagger"]
    table = label_table(clips, labels="future", stride=5, progress=False).set_index("source")
    # 60 frames, 2 s of future needed: frames 0, 5, .. 35 -> 8 samples each, all at 5 m/s
    assert table.loc["clean", "samples"] == table.loc["dagger", "samples"] == 8
    assert table.loc["clean", ["brake", "turn"]].tolist() == [0, 0]  # straight at constant speed: the copycat is right
    assert table.loc["dagger", "turn"] == 8 and table.loc["dagger", "brake"] == 0  # the arc ends 2.9 m to the side
    assert table.loc["dagger", "swerve"] == 0  # the fixture's route bends with the arc: a bend, not a swerve
    tot = summarise(table.reset_index())
    assert tot.loc["dagger", "turn_%"] == 100.0 and np.isnan(tot.loc["dagger", "pull_away_%"])  # no sample at rest


def test_cli_counts_rejected_folders(tmp_path, capsys):
    write_clip(tmp_path, frames=40, yaw_rate=0.0)
    (tmp_path / "Broken_Embedded_Route9_Weather0").mkdir()
    out = tmp_path / "labels.csv"
    assert main([str(tmp_path), "--labels", "future", "--csv", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Broken_Embedded_Route9_Weather0: no anno/ folder" in text and "1 clips read, 1 rejected" in text
    assert out.read_text().splitlines()[0].startswith("source,scenario,clips,samples")


def test_dense_keys_are_the_braking_frames_between_the_stride_samples(tmp_path, monkeypatch):
    """A clip at 5 m/s that stops dead at frame 30: with `future` labels, frame f < 30 ends
    its 2 s label (30 - f) x 0.5 m ahead against constant velocity's 10 m, a brake
    (< 8 m) from frame 15 on; the stride-5 frames are already samples."""
    import gzip

    from deepsight.data.datamodule import select_keys
    from deepsight.data.label_stats import dense_keys

    clip = write_clip(tmp_path, frames=60, yaw_rate=0.0)
    stop = json.loads(gzip.open(clip / "anno" / "00030.json.gz").read())
    for i in range(30, 60):
        f = clip / "anno" / f"{i:05d}.json.gz"
        a = json.loads(gzip.open(f).read())
        a.update(x=stop["x"], y=stop["y"], speed=0.0)
        with gzip.open(f, "wt") as out:
            json.dump(a, out)
    clips = find_clips(tmp_path).clips
    extra = dense_keys(clips, 5, "brake", labels="future", progress=False)
    assert [k.frame for k in extra] == [f for f in range(15, 30) if f % 5]
    keys, dropped = select_keys(clips, 5, pad_history=True, extra=extra)
    assert dropped == 0 and [k.frame for k in keys] == sorted({*range(0, 40, 5), *(k.frame for k in extra)})

    # cached: the second call reads the file instead of the annotations; a broken file is named
    import deepsight.data.label_stats as ls
    from deepsight.cache import CacheError

    cache = tmp_path / "cache"
    assert dense_keys(clips, 5, "brake", labels="future", progress=False, cache=cache) == extra
    (file,) = cache.glob("dense-brake-*.json")
    monkeypatch.setattr(ls, "_dense_keys", None)  # reading the annotations again would fail
    assert dense_keys(clips, 5, "brake", labels="future", progress=False, cache=cache) == extra
    file.write_text("{not json")
    with pytest.raises(CacheError, match=file.name):
        dense_keys(clips, 5, "brake", labels="future", progress=False, cache=cache)


def test_dense_swerves_are_lane_departures_where_the_route_runs_straight_on(tmp_path):
    """An arc whose 2 s label ends 2.9 m to the side at every frame: a swerve while the far
    command point lies straight ahead (frames 0-19), a bend once it follows the arc."""
    import gzip

    from deepsight.data.label_stats import dense_keys

    clip = write_clip(tmp_path, frames=60, yaw_rate=0.3)
    for i in range(20):
        f = clip / "anno" / f"{i:05d}.json.gz"
        a = json.loads(gzip.open(f).read())
        a["x_command_far"] = a["x"] + 50.0 * np.cos(a["theta"])
        a["y_command_far"] = a["y"] + 50.0 * np.sin(a["theta"])
        with gzip.open(f, "wt") as out:
            json.dump(a, out)
    clips = find_clips(tmp_path).clips
    assert [k.frame for k in dense_keys(clips, 5, "swerve", labels="future", progress=False)] == \
        [f for f in range(20) if f % 5]
    assert [k.frame for k in dense_keys(clips, 5, "turn", labels="future", progress=False)] == \
        [f for f in range(40) if f % 5]


def test_close_counts_agents_in_the_lane_within_a_two_second_headway(tmp_path):
    """At 8 m/s the headway reaches 16 m: a car 12 m ahead (frames 0-9) is close, one
    20 m ahead (frames 10-19) or beside the lane (frames 20-29) is not; at 5 m/s nothing
    is fast, so nothing is close."""
    import gzip

    fast = write_clip(tmp_path, "ParkedObstacle_Embedded_Route1_Weather0", frames=60, speed=8.0, yaw_rate=0.0)
    slow = write_clip(tmp_path, "ParkedObstacle_Embedded_Route2_Weather0", frames=60, speed=5.0, yaw_rate=0.0)
    for clip in (fast, slow):
        for i in range(30):
            f = clip / "anno" / f"{i:05d}.json.gz"
            a = json.loads(gzip.open(f).read())
            dx, dy = (12.0, 0.0) if i < 10 else (20.0, 0.0) if i < 20 else (12.0, 4.0)
            a["bounding_boxes"].append({"class": "vehicle", "id": 7, "location": [a["x"] + dx, a["y"] + dy, 0],
                                        "rotation": [0, 0, 0], "extent": [2.4, 1.0, 0.8]})
            with gzip.open(f, "wt") as out:
                json.dump(a, out)
    clips = find_clips(tmp_path).clips
    table = label_table(clips, labels="future", stride=5, progress=False)
    assert table[["fast", "close", "close_brake"]].sum().tolist() == [8, 2, 0]  # frames 0 and 5 of the fast clip
    tot = summarise(table)
    assert tot.loc["clean", "close_%"] == 25.0 and tot.loc["clean", "close_brake_%"] == 0.0
    assert agents_close(clips, [SampleKey(1, 0)], np.array([8.0])).tolist() == [True]  # as fast, the slow clip's car
    # an annotation whose boxes are unreadable is named, not counted as clear (a new clip:
    # annotations already read are cached by path)
    bad = write_clip(tmp_path / "bad", frames=10, speed=8.0, yaw_rate=0.0)
    f = bad / "anno" / "00000.json.gz"
    a = json.loads(gzip.open(f).read())
    with gzip.open(f, "wt") as out:
        json.dump({**a, "bounding_boxes": []}, out)
    with pytest.raises(ClipError, match="00000.json.gz: bounding_boxes lack"):
        agents_close(find_clips(tmp_path / "bad").clips, [SampleKey(0, 0)], np.array([8.0]))
