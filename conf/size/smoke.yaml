# @package _global_
# size=smoke: every stage for real at the smallest size, in seconds: two expert clips of
# 30 s, a 2-layer width-64 model trained 4 steps on 56 x 84 images, target encoders
# pretrained 3 steps (conf/size_world/smoke_*.yaml). For the test suite and a first check
# that a new sweep or config runs end to end (`make sweeps SIZE=smoke`); its figures mean
# nothing. Its own data and runs folders, like size=demo.
paths:
  data: ${paths.root}/data/smoke
  runs: ${paths.root}/runs/smoke
data:
  collect:
    - [routes=train, routes.generate.seeds_per_scenario=1, max_routes=2, max_steps=300, workers=1]
  batch_size: 4
  stride: 4
  max_val_samples: 8
  val_fraction: 0.5
model:
  tiny_hidden: 64
  tiny_layers: 2
  tiny_heads: 4
  tiny_kv_heads: 2
  tiny_intermediate: 128
  tiny_vision_hidden: 32
  tiny_vision_layers: 2
  tiny_vision_heads: 2
  tiny_vision_intermediate: 64
  tiny_vocab: 384
  image_height: 56
  image_width: 84
trainer:
  max_steps: 4
  val_check_interval: 4
  log_every_n_steps: 1
  enable_progress_bar: false
# What this size changes in a table sweep (deepsight.sweep reads it; training ignores it):
# the grid's seeds (the tables' `seed: ${sweep.seeds}`), the routes driven of each route set
# (null: all), evaluation overrides and benchmark arguments added, and the wall time one
# training and one drive of each route set took on the 2-core laptop (null: not measured),
# from which a sweep prints its expected time before it starts.
sweep:
  size: smoke
  seeds: "0"
  max_routes: 2
  eval_overrides: [max_steps=40]
  bench_args: [--repeats, "2", --warmup, "0"]
  cost_s: {train: 10, dev10: 3, eval: 3, bench: 8}  # measured 2026-12-18 (encoder pretraining: + ~15 s)
