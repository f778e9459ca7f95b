# The paper's Table 5 (tab:closed_loop_ablation1): front-view vs BEV world targets, Dev10.
#   make sweep-target_view
defaults:
  - sweep_job
  - _self_

routes: [dev10]

table:
  name: target_view
  paper_label: tab:closed_loop_ablation1
  caption: Closed-loop evaluation results in Dev 10 routes for different view alignment.
  seeds: [0, 1, 2]
  describe: [{key: type, label: Type}]
  columns:
    - {key: RC, label: RC, source: closed_loop.dev10.route_completion, digits: 2, higher_better: true}
    - {key: IS, label: IS, source: closed_loop.dev10.infraction_score, digits: 2, higher_better: true}
    - {key: DS, label: DS, source: closed_loop.dev10.driving_score, digits: 2, higher_better: true}
  rows:
    - {id: "1", type: Front view, run: front_view, paper: {RC: 89.47, IS: 0.87, DS: 77.77}}
    - {id: "2", type: BEV view, run: bev_view, paper: {RC: 95.95, IS: 0.89, DS: 86.57}}
  claims:
    - {text: "BEV targets beat front-view targets (ID 2 vs 1)", column: DS, better: "2", worse: "1"}
  notes: |
    Both rows use the same target-encoder recipe (conf/world/dinov3.yaml: the same pretraining,
    five frames t+0 .. t+2 s, the same token pooling), applied to the row's view; only the view
    the targets come from differs. The BEV target is the embedded world's rgb_top_down camera
    with the route band tinted in (sensors bev.route_tint, on in every row). CoT on.
    ID 2 is the configuration of `full`: trained once per seed.

hydra:
  sweeper:
    params:
      row: 1,2
      seed: ${sweep.seeds}
