# World targets: VQ-VAE codebook indices of the future BEV frames (the FSDrive-style
# explicit-reconstruction baseline, trained with CE). Keys, types and defaults come from
# vae_schema (deepsight.targets.config: ViewConfig's view keys, VQVAEConfig under
# `encoder`); this file sets only what differs. Embedded default: 64 px, 8 x 8 codes, T = 64.
defaults:
  - vae_schema
  - _self_
encoder:
  pretrain:             # a folder written by `python -m deepsight.targets.pretrain world=vae`
    clips: ${paths.clips}
