# Clips written by the embedded world (python -m deepsight.sim.collect), Bench2Drive layout.
# Keys, types and defaults: deepsight.data.config.DataConfig (registered as data_schema);
# this file sets only what differs, which for the embedded world is nothing.
defaults:
  - data_schema
  - _self_
