# Fully sharded data parallel for the 3B model. The wrap policy needs Python classes, so
# the names below are resolved by deepsight.train (a YAML list is not converted).
defaults:
  - gpu
  - _self_
devices: auto
strategy: fsdp
num_nodes: 1
fsdp_wrap: [Qwen2_5_VLDecoderLayer, Qwen2_5_VLVisionBlock]
