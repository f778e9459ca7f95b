# The paper's nuScenes table (tab:nuscenes_results): open-loop planning on nuScenes, 6
# waypoints over 3 s (conf/data/nuscenes.yaml, deepsight.data.nuscenes). Train only; the
# figures are each run's final validation (results.json metrics). nuScenes is not on this
# machine: the rows (conf/ablation/nuscenes_*.yaml, their own run names) train on
# v1.0-trainval's official split (data.split=trainval: the devkit's 700 train scenes, every
# sample of its 150 val scenes scored) under data.root=data/nuscenes (put or link the
# dataroot there):
#   make sweep-nuscenes
defaults:
  - sweep_job
  - _self_

routes: []
train_overrides: [data.root=data/nuscenes, data.version=v1.0-trainval, data.split=trainval, data.max_val_samples=null]

table:
  name: nuscenes
  paper_label: tab:nuscenes_results
  caption: Open-loop planning on nuScenes (6 waypoints, 3 s), L2 (m) and collision rate (fraction), both conventions.
  seeds: [0, 1, 2]
  describe: [{key: method, label: Method}]
  columns:
    - {key: l1, label: "L2 1s (ST-P3)", source: ["metrics", "val/l2_stp3_1s"], digits: 2, higher_better: false}
    - {key: l2, label: "L2 2s (ST-P3)", source: ["metrics", "val/l2_stp3_2s"], digits: 2, higher_better: false}
    - {key: l3, label: "L2 3s (ST-P3)", source: ["metrics", "val/l2_stp3_3s"], digits: 2, higher_better: false}
    - {key: lavg, label: "L2 Avg. (ST-P3)", source: ["metrics", "val/l2_stp3_avg_3s"], digits: 2, higher_better: false}
    - {key: c1, label: "Col. 1s (ST-P3)", source: ["metrics", "val/col_stp3_1s"], digits: 4, higher_better: false}
    - {key: c2, label: "Col. 2s (ST-P3)", source: ["metrics", "val/col_stp3_2s"], digits: 4, higher_better: false}
    - {key: c3, label: "Col. 3s (ST-P3)", source: ["metrics", "val/col_stp3_3s"], digits: 4, higher_better: false}
    - {key: cavg, label: "Col. Avg. (ST-P3)", source: ["metrics", "val/col_stp3_avg_3s"], digits: 4, higher_better: false}
    - {key: u1, label: "L2 1s (UniAD)", source: ["metrics", "val/l2_1s"], digits: 2, higher_better: false}
    - {key: u2, label: "L2 2s (UniAD)", source: ["metrics", "val/l2_2s"], digits: 2, higher_better: false}
    - {key: u3, label: "L2 3s (UniAD)", source: ["metrics", "val/l2_3s"], digits: 2, higher_better: false}
    - {key: uc3, label: "Col. 3s (UniAD)", source: ["metrics", "val/col_3s"], digits: 4, higher_better: false}
    - {key: fail, label: "Parse failures", source: ["metrics", "val/decode_failures"], digits: 0, higher_better: false}
  rows:
    - {id: vlm, method: "Qwen2.5-VL (no WM, no CoT)", run: nuscenes_vlm, paper: {},
       needs: "no nuScenes runs (needs data=nuscenes data.root=...)"}
    - {id: fsdrive, method: "FSDrive* (VAE codes, five frames)", run: nuscenes_fsdrive,
       needs: "no nuScenes runs (needs data=nuscenes data.root=...)",
       paper: {l1: 0.27, l2: 0.33, l3: 0.56, lavg: 0.35, c1: 0.0007, c2: 0.0010, c3: 0.0024, cavg: 0.0014}}
    - {id: full, method: DeepSight, run: nuscenes_full,
       needs: "no nuScenes runs (needs data=nuscenes data.root=... and a CoT chat server, cot.chat.url)",
       paper: {l1: 0.16, l2: 0.31, l3: 0.52, lavg: 0.33, c1: 0.0002, c2: 0.0007, c3: 0.0027, cavg: 0.0012}}
  claims:
    - {text: "DeepSight's L2 is below FSDrive*'s", column: lavg, better: full, worse: fsdrive}
    - {text: "DeepSight's L2 is below the plain VLM's", column: lavg, better: full, worse: vlm}
  notes: |
    The paper's numbers follow VAD / FSDrive, i.e. the ST-P3 convention (the mean over the
    waypoints up to the horizon); its collision rates are printed in % and are given here as
    fractions (0.07 % = 0.0007). UniAD's convention (the value at the horizon; collisions with
    vehicles only) is shown beside them. Avg. = the mean of the 1, 2 and 3 s values. Ego box:
    the protocol's 4.084 x 1.85 m, 0.5 m ahead of the pose; steps where the recorded ego box
    itself collides are left out of ST-P3's rate. Parse failures are counted and scored with
    the decoder's fallback, never skipped. The driving command comes from the recorded
    future's lateral offset at 3 s (the benchmark's convention: it leaks the future's
    direction); the target point is a fixed point per command. The paper's other rows (VAD
    0.41/0.70/1.05/0.72 m, 0.07/0.18/0.43/0.23 %; LAW 0.26/0.57/1.01/0.61 m,
    0.14/0.21/0.54/0.30 %; World4Drive 0.23/0.47/0.81/0.50 m, 0.02/0.12/0.33/0.16 %) are
    published methods, not run here. The validation scenes are nuScenes' official val split
    (data.split=trainval: 150 scenes, every sample; the devkit's lists in
    deepsight.data.nuscenes_splits), the training scenes its 700 train scenes. The world-model rows predict five
    keyframes 0.5 s apart as BEV class maps drawn from the boxes (nuScenes has no top-down
    camera), their target encoder pretrained on the same scenes; FSDrive* has no text CoT (its
    chain of thought is the predicted frames), DeepSight's CoT targets come from the chat
    annotator (a VLM server at cot.chat.url: nuScenes has no privileged scene labels).

hydra:
  sweeper:
    params:
      row: vlm,fsdrive,full
      seed: ${sweep.seeds}
