# World targets: VQ-VAE codebook indices of the future BEV frames (the FSDrive-style
# explicit-reconstruction baseline, trained with CE). Mirrors ViewConfig and VQVAEConfig.
name: vae
mode: codes
frames: 5
view: bev
source: rgb_top_down
bev:
  meters_per_pixel: null
  ego_pixel: null
fill: [0, 0, 0]
cache_dir: ${paths.cache}/targets
encoder:
  kind: vqvae
  pretrained: null      # a folder written by `python -m deepsight.targets.pretrain world=vae`
  image_size: 64
  downsamples: 3        # 64 / 2**3 = 8 x 8 latent grid: T = 64
  channels: 64
  code_dim: 32
  codebook_size: 256
  commitment: 0.25
  ema_decay: 0.99
  batch_size: 64        # images per encode forward
  device: auto          # where encode runs: auto (GPU if any) | cpu | cuda
  require_cached: false
  pretrain:
    clips: ${paths.clips}
    steps: 1500
    batch: 32
    lr: 1.0e-3
    warmup_steps: 50
    restart_every: 50
    max_images: 4000
    holdout: 0.2
    seed: 0
