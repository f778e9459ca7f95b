# Adaptive chain-of-thought targets (paper Sec. 3.3, App. A): annotate, filter, classify.
# The keys, their types and defaults: deepsight.cot.pipeline.CotConfig (chat: the
# annotators' ChatConfig, filter: format_filter.FilterConfig). The annotation runs once
# per frame and is cached; see src/deepsight/cot/pipeline.py.
defaults:
  - cot_schema
  - _self_

cache_dir: ${paths.cache}/cot
