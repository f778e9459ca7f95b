# The paper's Table 2 (tab: multi-ability): success rate per ability on the evaluation routes.
#   make sweep-multi_ability   (the same runs and evaluations as main_results: nothing new
#   is trained or driven when that sweep has run)
defaults:
  - sweep_job
  - _self_

routes: [eval]

table:
  name: multi_ability
  paper_label: "tab: multi-ability"
  caption: Multi-ability results (success rate per ability, %) on the evaluation routes.
  seeds: [0, 1, 2]
  describe: [{key: method, label: Method}]
  figure: {kind: grouped}  # every ability per row
  columns:
    - {key: Merging, label: Merging, source: closed_loop.eval.abilities.Merging, digits: 2, higher_better: true}
    - {key: Overtaking, label: Overtaking, source: closed_loop.eval.abilities.Overtaking, digits: 2, higher_better: true}
    - {key: Emergency_Brake, label: Emergency Brake, source: closed_loop.eval.abilities.Emergency_Brake, digits: 2, higher_better: true}
    - {key: Give_Way, label: Give Way, source: closed_loop.eval.abilities.Give_Way, digits: 2, higher_better: true}
    - {key: Traffic_Signs, label: Traffic Sign, source: closed_loop.eval.abilities.Traffic_Signs, digits: 2, higher_better: true}
    - {key: mean, label: Mean, source: closed_loop.eval.abilities.mean, digits: 2, higher_better: true}
  rows:
    - {id: expert, method: Expert (privileged), reference: expert, paper: {}}
    - {id: cs, method: Constant speed, reference: constant_speed, paper: {}}
    - {id: vlm, method: "Qwen2.5-VL (no WM, no CoT)", run: baseline, paper: {}}
    - {id: full, method: DeepSight, run: full, paper: {Merging: 60.00, Overtaking: 91.11, Emergency_Brake: 78.33, Give_Way: 50.00, Traffic_Signs: 71.58, mean: 70.20}}
  claims:
    - {text: "DeepSight beats constant speed on Emergency Brake", column: Emergency_Brake, better: full, worse: cs}
    - {text: "DeepSight beats constant speed on the mean ability", column: mean, better: full, worse: cs}
  notes: |
    Ability = success rate over the routes of that ability (Bench2Drive's definition,
    deepsight.metrics); 16 embedded routes per ability.

hydra:
  sweeper:
    params:
      row: expert,cs,vlm,full
      seed: ${sweep.seeds}
