# @package _global_
# The laptop recipe (the default): conf/train.yaml and its groups as they are. The other
# sizes: smoke (seconds: every stage, no meaning), demo (make demo, about 6 minutes here)
# and paper (GPUs: Qwen2.5-VL-3B, DINOv3-L, Bench2Drive).
sweep:  # what this size changes in a table sweep (see conf/size/smoke.yaml)
  size: small
  seeds: 0,1,2
  cost_s: {train: 1320, dev10: 120, eval: 870, bench: null}
