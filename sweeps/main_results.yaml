# The paper's Table 1 (tab: main result): closed loop on the evaluation routes, with the
# reference rows (the privileged expert, constant speed) and the plain VLM.
#   make sweep-main_results
defaults:
  - sweep_job
  - _self_

routes: [eval]

table:
  name: main_results
  paper_label: "tab: main result"
  caption: Closed-loop results on the embedded world's evaluation routes (Bench2Drive metrics).
  seeds: [0, 1, 2]
  describe: [{key: method, label: Method}]
  columns:
    - {key: DS, label: DS, source: closed_loop.eval.driving_score, digits: 2, higher_better: true}
    - {key: SR, label: SR (%), source: closed_loop.eval.success_rate, digits: 2, higher_better: true}
    - {key: Eff, label: Efficiency, source: closed_loop.eval.efficiency, digits: 2, higher_better: true}
    - {key: Comf, label: Comfortness, source: closed_loop.eval.comfortness, digits: 2, higher_better: true}
  rows:
    - {id: expert, method: Expert (privileged), reference: expert, paper: {}}
    - {id: cs, method: Constant speed, reference: constant_speed, paper: {}}
    - {id: vlm, method: "Qwen2.5-VL (no WM, no CoT)", run: baseline, paper: {DS: 58.16, SR: 28.18, Eff: 190.76}}
    - {id: wm, method: DeepSight w/o adaptive CoT, run: wm_no_cot, paper: {DS: 84.52, SR: 65.91, Eff: 198.80, Comf: 14.25}}
    - {id: full, method: DeepSight, run: full, paper: {DS: 86.23, SR: 71.36, Eff: 201.71, Comf: 16.11}}
  claims:
    - {text: "DeepSight beats the plain VLM", column: DS, better: full, worse: vlm}
    - {text: "DeepSight beats constant speed", column: DS, better: full, worse: cs}
    - {text: "Adaptive CoT adds to the world model", column: DS, better: full, worse: wm}
  notes: |
    The paper's rows are CARLA Bench2Drive's 220 routes; these are the embedded world's 80
    evaluation routes (conf/routes/eval.yaml, 16 per ability). The plain-VLM row's paper values
    are Table 6's ID 1 (no world model, no CoT), the same configuration. The expert and
    constant speed are deterministic: one run each. The published methods of the paper's
    table (TCP, UniAD, ...) were not run here.

hydra:
  sweeper:
    params:
      row: expert,cs,vlm,wm,full
      seed: ${sweep.seeds}
