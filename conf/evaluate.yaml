# Closed-loop evaluation in the embedded world, scored as Bench2Drive:
#   python -m deepsight.evaluate agent=expert routes=dev10 [workers=2] [out=DIR]
# Writes results/, metric/, merged.json and metrics.json into `out` (default: the run dir);
# re-running with the same `out` skips routes that already have a result.
defaults:
  - paths: default
  - agent: expert
  - routes: dev10
  - sim: default
  - sensors: default   # used only when the agent asks for sensor outputs
  - _self_

out: null          # results folder (null: the Hydra run dir below)
workers: 2         # processes, one route each at a time; 1 runs in this process
max_steps: null    # cap on steps per route (null: until a criterion ends it)
max_routes: null   # drive only the route set's first N routes (null: all)
video: worst       # MP4 replays into <out>/videos: worst (the 3 lowest DS) | all | none

hydra:
  job:
    chdir: false
  run:
    dir: ${first:${out},${paths.runs}/evaluate/${now:%Y-%m-%d_%H-%M-%S}}  # out= holds its own .hydra and log
  sweep:
    dir: ${paths.runs}/evaluate/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
