# @package _global_
# Table 4, ID 1: explicit reconstruction (FSDrive-style VQ-VAE codes), one future frame (t + 0.5 s).
defaults:
  - override /world: vae
name: vae_one
world:
  frames: 1
  start: 0.5
