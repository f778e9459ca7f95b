# The paper's backbone (Tables 9-10). Weights and tokenizer from a local folder:
#   model.pretrained=/models/Qwen2.5-VL-3B-Instruct   (never a hub name)
# Train with trainer=gpu|ddp|fsdp (bf16-mixed); the paper: lr 2e-5 (2e-4 in its appendix).
defaults:
  - tiny
  - _self_
backbone: qwen2_5_vl_3b
pretrained: null
dtype: bfloat16
gradient_checkpointing: true
vision_seed: null
ego_embedding: false  # the paper: Qwen reads the ego state from the text
ego_far_route: true  # also the far command point (~50 m ahead) in the ego text
cache_vision: false  # the 3B tower's features of a full Bench2Drive set are too large to keep
image_height: 252
image_width: 448
