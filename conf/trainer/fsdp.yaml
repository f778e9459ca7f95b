# Fully sharded data parallel for the 3B model. The wrap policy needs Python classes, so
# the names below are resolved by deepsight.train (a YAML list is not converted).
defaults:
  - gpu
  - _self_
devices: auto
strategy: fsdp
num_nodes: 1
# Only these blocks get their own FSDP unit (and activation checkpointing): the token
# embedding and the LM head, whose weights the 3B model ties, stay together in the root
# unit, so the tie survives sharding.
fsdp_wrap: [Qwen2_5_VLDecoderLayer, Qwen2_5_VLVisionBlock]
