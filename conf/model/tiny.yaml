# A small Qwen2.5-VL with random weights that trains on 2 CPU cores. The keys, their types
# and defaults: deepsight.model.config.ModelConfig (the random frozen vision tower drawn
# from vision_seed 0, shared by every run and its one feature cache; cache_vision on).
defaults:
  - model_schema
  - _self_

tokenizer_cache: ${paths.cache}/tokenizer
ego_far_route: true  # also the far command point (~50 m ahead) in the ego text and vector: the turn ahead before the ego is in it
