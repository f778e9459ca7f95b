# `make demo`: the main job at demo size (conf/size/demo.yaml) as a one-seed sweep of three
# rows: the privileged expert, constant speed, and the full DeepSight model trained from
# a freshly collected small clip set, all driven closed loop on dev10; then
# `python -m deepsight.reports --sweeps sweeps/demo --runs runs/demo` writes the table.
# Not a paper table (so not in sweeps/, which `make sweeps` and `make reports` read).
#   python -m deepsight.sweep -m --config-dir sweeps/demo --config-name demo
defaults:
  - sweep_job
  # every row at size=demo (conf/size/demo.yaml; the full row's DINO target encoder
  # pretrained 100 steps, conf/size_world/demo_dinov3.yaml), in data/demo and runs/demo
  - override size: demo
  - _self_

routes: [dev10]
wandb:
  enabled: false

table:
  name: demo
  paper_label: "tab: main result"
  caption: "make demo: dev10 closed loop, demo size (16 clips, 250 steps; not the default recipe)"
  seeds: [0]
  describe: [{key: method, label: Method}]
  columns:
    - {key: DS, label: DS, source: closed_loop.dev10.driving_score, digits: 2, higher_better: true}
    - {key: RC, label: RC, source: closed_loop.dev10.route_completion, digits: 2, higher_better: true}
    - {key: IS, label: IS, source: closed_loop.dev10.infraction_score, digits: 3, higher_better: true}
    - {key: SR, label: SR (%), source: closed_loop.dev10.success_rate, digits: 1, higher_better: true}
    - {key: L2, label: val L2 (m), source: [metrics, val/l2_avg], digits: 3, higher_better: false}
  rows:
    - {id: expert, method: Expert (privileged), reference: expert, paper: {}}
    - {id: cs, method: Constant speed, reference: constant_speed, paper: {}}
    - {id: full, method: DeepSight (demo size), run: full, paper: {}}
  claims: []
  notes: |
    A demo of every stage (collection, CoT annotation, target-encoder pretraining, feature
    caching, training, closed-loop driving, Bench2Drive scoring, the report), sized to run in
    about 10 minutes on a 2-core laptop: one expert clip per scenario type, 250 steps. Its
    model is far from the default recipe's (see the README's closed-loop table), so expect
    it below constant speed. One seed: no spread.

hydra:
  sweeper:
    params:
      row: expert,cs,full
      seed: "0"
