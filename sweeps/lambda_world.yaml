# The paper's appendix sensitivity table (tab:lamuda): lambda_world in {0.5, 1, 2}, Dev10.
#   make sweep-lambda_world
defaults:
  - sweep_job
  - _self_

routes: [dev10]

table:
  name: lambda_world
  paper_label: tab:lamuda
  caption: Sensitivity analysis of the hyperparameter lambda_world (Dev10).
  seeds: [0, 1, 2]
  describe: [{key: lam, label: lambda_world}]
  figure: {kind: curve, x: lam, column: DS}  # DS against lambda_world
  columns:
    - {key: RC, label: RC, source: closed_loop.dev10.route_completion, digits: 2, higher_better: true}
    - {key: IS, label: IS, source: closed_loop.dev10.infraction_score, digits: 2, higher_better: true}
    - {key: DS, label: DS, source: closed_loop.dev10.driving_score, digits: 2, higher_better: true}
  rows:
    - {id: "0.5", lam: "0.5", run: lambda_0_5, paper: {RC: 88.23, IS: 0.89, DS: 78.93}}
    - {id: "1", lam: "1.0", run: lambda_1, paper: {RC: 95.95, IS: 0.89, DS: 86.57}}
    - {id: "2", lam: "2.0", run: lambda_2, paper: {RC: 89.12, IS: 0.89, DS: 79.82}}
  claims:
    - {text: "lambda_world = 1 beats 0.5", column: DS, better: "1", worse: "0.5"}
    - {text: "lambda_world = 1 beats 2", column: DS, better: "1", worse: "2"}
  notes: |
    lambda_traj = lambda_cot = 1 in every row (the paper's calibration); DINOv3, five BEV
    frames, CoT on. lambda = 1 is the configuration of `full`: trained once per seed.

hydra:
  sweeper:
    params:
      row: "0.5,1,2"
      seed: ${sweep.seeds}
