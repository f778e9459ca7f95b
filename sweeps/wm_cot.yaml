# The paper's Table 6 (tab:method_comparison): world model x adaptive CoT, evaluation routes.
#   make sweep-wm_cot
defaults:
  - sweep_job
  - _self_

routes: [eval]

table:
  name: wm_cot
  paper_label: tab:method_comparison
  caption: Ablation of the world model (WM) and adaptive CoT on the evaluation routes.
  seeds: [0, 1, 2]
  describe: [{key: wm, label: WM}, {key: cot, label: ADA-CoT}]
  columns:
    - {key: DS, label: DS, source: closed_loop.eval.driving_score, digits: 2, higher_better: true}
    - {key: SR, label: SR, source: closed_loop.eval.success_rate, digits: 2, higher_better: true}
    - {key: Eff, label: Eff, source: closed_loop.eval.efficiency, digits: 2, higher_better: true}
  rows:
    - {id: "1", wm: "no", cot: "no", run: no_wm_no_cot, paper: {DS: 58.16, SR: 28.18, Eff: 190.76}}
    - {id: "2", wm: "no", cot: "yes", run: no_wm_cot, paper: {DS: 69.87, SR: 42.27, Eff: 187.39}}
    - {id: "3", wm: "yes", cot: "no", run: wm_no_cot, paper: {DS: 84.52, SR: 65.91, Eff: 198.80}}
    - {id: "4", wm: "yes", cot: "yes", run: full, paper: {DS: 86.23, SR: 71.36, Eff: 201.71}}
  claims:
    - {text: "Adaptive CoT alone improves SR (ID 2 vs 1)", column: SR, better: "2", worse: "1"}
    - {text: "The world model helps more than CoT alone (ID 3 vs 2)", column: DS, better: "3", worse: "2"}
    - {text: "World model and CoT together are best (ID 4 vs 3)", column: DS, better: "4", worse: "3"}
  notes: |
    ID 1 is the configuration of `baseline` (the plain VLM): trained once per seed. The
    paper's 220 CARLA routes are the embedded world's 80 evaluation routes here.

hydra:
  sweeper:
    params:
      row: 1,2,3,4
      seed: ${sweep.seeds}
