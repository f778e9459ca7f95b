# A small Qwen2.5-VL with random weights that trains on 2 CPU cores (deepsight.model.config.ModelConfig).
backbone: tiny
pretrained: null
dtype: float32
attn_implementation: sdpa
freeze_vision: true
gradient_checkpointing: false
vision_seed: 0  # the random frozen tower is shared by every run (one feature cache)
cache_vision: true  # read the frozen tower's outputs from disk instead of recomputing them
tiny_hidden: 256
tiny_layers: 4
tiny_heads: 4
tiny_kv_heads: 2
tiny_intermediate: 512
tiny_vision_hidden: 128
tiny_vision_layers: 4
tiny_vision_heads: 4
tiny_vision_intermediate: 256
action_init: fourier
tiny_vocab: 1024
tokenizer_cache: ${paths.cache}/tokenizer
image_height: 84
image_width: 140
history_frames: 4
text_decimals: 1
ego_past_waypoints: false
ego_embedding: true  # the ego numbers also as one embedded token: a from-scratch LLM cannot learn digit arithmetic in minutes
ego_far_route: true  # also the far command point (~50 m ahead) in the ego text and vector: the turn ahead before the ego is in it
max_cot_tokens: 48
