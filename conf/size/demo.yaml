# @package _global_
# `make demo`: the whole story in about 10 minutes on a 2-core laptop. One expert clip per
# scenario type (16), 250 training steps (the demo sweep also shortens the DINO target
# encoder's pretraining, a key only world=dinov3 has): a
# model that shows every stage working, not one that drives well (the default recipe,
# size=small, is what the README's tables measure). Its own data and runs folders, so it
# never mixes with the default recipe's clips (and its caches are its own).
paths:
  data: ${paths.root}/data/demo
  runs: ${paths.root}/runs/demo
data:
  collect:
    - [routes=train, routes.generate.seeds_per_scenario=1, workers=2]
  max_val_samples: 64
trainer:
  max_steps: 250
  val_check_interval: 250
sweep:  # what this size changes in a table sweep (see conf/size/smoke.yaml)
  size: demo
  seeds: "0"
  cost_s: {train: 200, dev10: 50, eval: null, bench: null}
