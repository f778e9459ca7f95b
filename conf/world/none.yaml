# No world targets: the model has no world queries and samples have no `world_target`.
defaults:
  - none_schema
  - _self_
