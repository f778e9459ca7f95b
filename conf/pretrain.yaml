# python -m deepsight.targets.pretrain world=dinov3|vae [force=true]
# Pretrains the embedded target encoder on the clips once and caches it (see the module doc).
defaults:
  - paths: default
  - world: dinov3
  - _self_
force: false  # retrain even when a cached encoder for this config and data exists
hydra:
  run:
    dir: ${paths.runs}/pretrain/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${paths.runs}/pretrain_multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
