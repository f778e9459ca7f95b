# @package _global_
# Table 4, ID 3: VQ-VAE codes for five frames, predicted autoregressively.
defaults:
  - override /world: vae
name: vae_five
world:
  frames: 5
