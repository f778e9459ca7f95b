# @package _global_
# size=smoke with world=dinov3 (train.yaml picks ${size}_${world} when it exists): a
# 1-layer target encoder pretrained 3 steps.
world:
  encoder:
    hidden_size: 32
    layers: 1
    heads: 2
    pretrain: {steps: 3, batch: 8, max_images: 48, warmup_steps: 1, freeze_last_layer_steps: 1}
