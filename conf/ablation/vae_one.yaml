# @package _global_
# Table 4, ID 1: explicit reconstruction (FSDrive-style VQ-VAE codes), one frame.
defaults:
  - override /world: vae
name: vae_one
world:
  frames: 1
