"""The `data` config group (conf/data/*.yaml) as one typed record, and its structured
config: each data file starts from `data_schema` (Hydra's ConfigStore), so the YAML holds
only what it sets and `data.stride=abc` fails when the config is composed."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from deepsight.config import ConfigError, schema_node
from deepsight.data.clips import FORMATS
from deepsight.data.samples import LABELS

# Bench2Drive's six cameras, by their clip folders
CAMERAS = ("rgb_front", "rgb_front_left", "rgb_front_right", "rgb_back", "rgb_back_left", "rgb_back_right")


def _default_collect() -> list[list[str]]:
    # clean expert drives of 8 seeded routes per scenario type, then 8 more routes per type
    # (other seeds) driven with DART noise on the executed control and labelled with the
    # expert's plan: the recoveries a learner needs
    return [["routes=train", "routes.generate.seeds_per_scenario=8", "workers=2"],
            ["routes=train", "routes.generate.seeds_per_scenario=8", "routes.generate.seed_start=200000",
             "routes.generate.id_start=200000", "noise.enabled=true", "workers=2"]]


@dataclass
class DataConfig:
    name: str = "embedded"
    clips: str = "${paths.clips}"  # a folder of clips in the Bench2Drive layout
    # Whose conventions the annotations are in: embedded (the workbench's, as the embedded
    # world writes them) | bench2drive (a downloaded set: CARLA's compass `theta`, the ego's
    # box first, NaN compasses; converted once by deepsight.data.bench2drive)
    format: str = "embedded"
    # A list of the clips to use under `clips` (one name a line, or Bench2Drive's split
    # JSON), e.g. the 10 clips of Bench2Drive's mini set inside a base download; a listed
    # clip with no folder is an error naming it, unless `skip_missing_clips` (counted)
    split_file: str | None = None
    skip_missing_clips: bool = False
    # nuScenes (data.format=nuscenes, conf/data/nuscenes.yaml): the dataroot holding
    # <version>/*.json and samples/CAM_*/ (`clips` is then <root>/<version>), and the scenes
    # to use: the devkit's lists train | val | mini_train | mini_val, or a protocol pair
    # whose second list is the validation set, trainval (v1.0-trainval's 700 / 150: the
    # planning benchmark) | mini (v1.0-mini's 8 / 2); null: every scene of the version,
    # validation by val_fraction (deepsight.data.nuscenes_splits)
    root: str | None = None
    version: str = "v1.0-mini"
    split: str | None = None
    # future positions per label, 0.5 s apart: 4 (2 s, the embedded world and Bench2Drive);
    # nuScenes' protocol 6 (3 s). Must equal actions.waypoints (checked before training)
    waypoints: int = 4
    # true: a sample that needs a missing or corrupt frame (annotation or JPEG) is skipped
    # and counted (data.format=bench2drive; false: an error naming the clip and frame)
    skip_bad_frames: bool = False
    cameras: list[str] = field(default_factory=lambda: list(CAMERAS))
    history_camera: str = "rgb_front"  # the camera whose past frames the model also sees
    # yaw = theta + offset, for a dataset whose theta is a yaw off by a constant: 0 for both
    # formats (embedded clips store the yaw; data.format=bench2drive converts the compass)
    theta_offset: float = 0.0
    stride: int = 5  # a sample every 0.5 s (frames 0.1 s apart are near duplicates)
    # Samples from frame 0, history before the route start repeating its first frame: the
    # pull-away from rest is what the agent faces first (without it no sample shows it).
    pad_history: bool = True
    # Trajectory labels: expert_plan (the expert's planned positions, anno `expert_plan`;
    # on noisy frames the recovery) | future (the ego's recorded positions)
    labels: str = "expert_plan"
    # At rest, give pulling-away and waiting samples the same total weight
    # (deepsight.data.balance): the recorded data mostly wait, and a cloned policy then
    # never leaves a route start.
    balance_standstill: bool = True
    # > 0: samples that constant velocity (the copycat) misses weigh 1 + gain x error / mean
    # error (deepsight.data.balance.keyframe_weights; 0 = off). 4 rather than 1: dev10 48.94
    # against 34.00 on the same 448 clips (README, r5)
    keyframe_gain: float = 4.0
    # true: also every frame between the every-`stride` samples whose label brakes
    # (deepsight.data.label_stats.dense_keys): braking is rare (2-4 % of the expert's
    # moving samples) and its distinct recorded states are otherwise used one in five.
    # On: eval DS 42.94 +- 3.04 over seeds 0-2 against 38.27 off, seed 0 (README, r9, r5)
    dense_brakes: bool = True
    # the same for the frames at rest whose label pulls away (category `pull_away`): a
    # junction's pull-away after a wait is one sample in `stride` frames of one moment
    dense_pull_aways: bool = False
    # the same for the frames whose label leaves the lane while the route says "follow
    # lane" (category `swerve`: passing an obstacle, making room): 1-3 % of moving samples
    dense_swerves: bool = False
    # > 0: this share of training samples (a fixed draw per frame) hide the ego's speed,
    # acceleration and past positions (set to 0), as ChauffeurNet's past-motion dropout
    # against the copycat policy that repeats its own motion; validation and the agent
    # always see them. 0 = off
    speed_dropout: float = 0.0
    # > 0: the hazard head's "agent ahead" label reaches as far as the ego drives in this
    # many seconds at its recorded speed, never under 15 m (deepsight.data.scene_facts.
    # hazard_range): a time headway instead of a fixed range, which at 8 m/s is under 2 s.
    # In the expert's data a 3 s flag at speed is mostly car following, not braking
    # (docs/driving_results.md). 0 = the fixed 15 m
    hazard_headway_s: float = 0.0
    val_fraction: float = 0.15  # of clips, stratified by scenario type
    # validation samples, evenly spaced over the val clips (null: every one, as a
    # benchmark's protocol scores its whole val split)
    max_val_samples: int | None = 192
    batch_size: int = 8
    num_workers: int = 0
    # When `clips` holds no clip, each collection here is run first (python -m
    # deepsight.sim.collect with these overrides, out=<clips>).
    collect_if_missing: bool = True
    collect: list[list[str]] = field(default_factory=_default_collect)

    @classmethod
    def from_cfg(cls, node: Any) -> DataConfig:
        """The record of a composed `data` node (resolved), checked."""
        d = OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else dict(node)
        unknown = sorted(set(d) - set(cls.__dataclass_fields__))
        if unknown:
            raise ConfigError(f"data: unknown key(s) {unknown}")
        cfg = cls(**d)
        if cfg.labels not in LABELS:
            raise ConfigError(f"data.labels={cfg.labels!r}: must be one of {list(LABELS)}")
        if cfg.stride < 1:
            raise ConfigError(f"data.stride must be >= 1, got {cfg.stride}")
        if cfg.format not in FORMATS:
            raise ConfigError(f"data.format={cfg.format!r}: must be one of {list(FORMATS)}")
        if cfg.hazard_headway_s < 0:
            raise ConfigError(f"data.hazard_headway_s must be >= 0 (0 = the fixed 15 m), got {cfg.hazard_headway_s}")
        if cfg.waypoints < 1:
            raise ConfigError(f"data.waypoints must be >= 1, got {cfg.waypoints}")
        if cfg.split is not None and cfg.format != "nuscenes":
            raise ConfigError(f"data.split={cfg.split!r}: only for data.format=nuscenes (elsewhere data.split_file)")
        if cfg.format == "nuscenes":
            from deepsight.data.nuscenes import PROTOCOLS, SPLITS

            if cfg.split is not None and cfg.split not in {**SPLITS, **PROTOCOLS}:
                raise ConfigError(f"data.split={cfg.split!r}: must be one of {[*SPLITS, *PROTOCOLS]} or null "
                                  "(every scene of data.version)")
            if cfg.labels != "future" or cfg.theta_offset:
                raise ConfigError("data.format=nuscenes needs data.labels=future and data.theta_offset=0 (the "
                                  "reader converts nuScenes' poses itself; there is no expert plan)")
        if cfg.format == "bench2drive" and cfg.theta_offset:
            raise ConfigError(f"data.theta_offset={cfg.theta_offset}: must be 0 with data.format=bench2drive "
                              "(the reader turns Bench2Drive's compass into yaw itself)")
        if cfg.format == "bench2drive" and cfg.labels == "expert_plan":
            raise ConfigError("data.labels=expert_plan: Bench2Drive clips have no expert_plan; "
                              "use data.labels=future (the recorded positions)")
        return cfg


ConfigStore.instance().store(group="data", name="data_schema", node=schema_node(DataConfig))
