# @package _global_
# size=smoke with world=vae: a small VQ-VAE pretrained 3 steps.
world:
  encoder:
    channels: 16
    code_dim: 8
    codebook_size: 32
    pretrain: {steps: 3, batch: 8, max_images: 48, warmup_steps: 1}
