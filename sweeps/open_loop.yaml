# Open-loop planning error on the validation clips (the embedded world's stand-in for the
# paper's nuScenes table, tab:nuscenes_results). Needs no closed-loop drive: the figures
# come from each run's final validation (results.json metrics).
#   make sweep-open_loop   (routes: [] -- train only)
defaults:
  - sweep_job
  - _self_

routes: []

table:
  name: open_loop
  paper_label: tab:nuscenes_results
  caption: Open-loop L2 (m) on the validation split of the embedded clips, both conventions.
  seeds: [0, 1, 2]
  describe: [{key: method, label: Method}]
  columns:
    - {key: u1, label: "L2 1s (UniAD)", source: ["metrics", "val/l2_1s"], digits: 3, higher_better: false}
    - {key: u2, label: "L2 2s (UniAD)", source: ["metrics", "val/l2_2s"], digits: 3, higher_better: false}
    - {key: s1, label: "L2 1s (ST-P3)", source: ["metrics", "val/l2_stp3_1s"], digits: 3, higher_better: false}
    - {key: s2, label: "L2 2s (ST-P3)", source: ["metrics", "val/l2_stp3_2s"], digits: 3, higher_better: false}
    - {key: c1, label: "Col. 1s (UniAD)", source: ["metrics", "val/col_1s"], digits: 3, higher_better: false}
    - {key: c2, label: "Col. 2s (UniAD)", source: ["metrics", "val/col_2s"], digits: 3, higher_better: false}
    - {key: cs1, label: "Col. 1s (ST-P3)", source: ["metrics", "val/col_stp3_1s"], digits: 3, higher_better: false}
    - {key: cs2, label: "Col. 2s (ST-P3)", source: ["metrics", "val/col_stp3_2s"], digits: 3, higher_better: false}
    - {key: cv, label: "L2 avg, constant velocity", source: ["metrics", "val/l2_cv_avg"], digits: 3, higher_better: false}
  rows:
    - {id: vlm, method: "Qwen2.5-VL (no WM, no CoT)", run: baseline, paper: {}}
    - {id: vae, method: FSDrive-style VAE codes (five frames), run: vae_five, paper: {}}
    - {id: full, method: DeepSight, run: full, paper: {}}
  claims:
    - {text: "DeepSight's 2 s error is below the plain VLM's", column: u2, better: full, worse: vlm}
  notes: |
    The paper reports nuScenes (6 waypoints over 3 s, with collision rates); these are the
    embedded clips' 4 waypoints over 2 s, so the paper's numbers are not comparable and not
    shown. UniAD: the error at the horizon; ST-P3: the mean over the waypoints up to it.
    Collision rate (a fraction in 0..1; the paper prints %): the ego box on each
    planned waypoint against the annotated agents at that time (deepsight.metrics.open_loop).
    UniAD: vehicles, at the horizon, over all samples; ST-P3: vehicles and walkers, the mean over
    the steps up to it, leaving out steps where the recorded ego box itself overlaps an agent. The
    ego box is the annotated ego's, not nuScenes' 4.084 x 1.85 m. Runs trained before the rates
    were logged (2026-12-17) lack these columns.
    Open loop is a proxy: the paper's claims are judged on the closed-loop tables.

hydra:
  sweeper:
    params:
      row: vlm,vae,full
      seed: ${sweep.seeds}
