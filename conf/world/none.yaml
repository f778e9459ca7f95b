# No world targets: the model has no world queries and samples have no `world_target`.
name: none
mode: none
