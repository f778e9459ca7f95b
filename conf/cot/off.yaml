# No chain of thought: samples carry no `cot` and the model gets no CoT tokens or loss.
# The other keys (deepsight.cot.pipeline.CotConfig) then do not change a run, and its
# identity (deepsight.runinfo.run_config) leaves them out.
defaults:
  - cot_schema
  - _self_

enabled: false
