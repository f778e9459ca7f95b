# World targets: frozen DINOv3 features (CLS + patch tokens, registers dropped) of the future
# BEV frames warped into the current ego frame (the paper's default). Mirrors
# deepsight.targets: ViewConfig (frames..fill) and DinoV3EncoderConfig (encoder).
name: dinov3
mode: features          # features | codes | none
frames: 5               # 1..5 frames at t + 0, 0.5, .. 2.0 s (paper: 1 or 5)
view: bev               # bev | front
source: rgb_top_down    # bev only: rgb_top_down | bev_semantic (colourised)
bev:                    # used only for clips whose meta.json has no `bev` (Bench2Drive)
  meters_per_pixel: null
  ego_pixel: null       # [row, col]; null: the image centre
fill: [0, 0, 0]         # RGB of warped pixels with no source
cache_dir: ${paths.cache}/targets
encoder:
  kind: dinov3
  pretrained: null      # e.g. /local/dinov3-vitl16 (also set image_size=256: T = 257, D = 1024)
  image_size: 64        # embedded default: 4 x 4 patches, T = 17, D = 128
  patch_size: 16
  hidden_size: 128
  layers: 4
  heads: 4
  registers: 4
  batch_size: 64        # images per encode forward
  device: auto          # where encode runs: auto (GPU if any) | cpu | cuda
  require_cached: false # true: fail (naming the pretrain command) instead of pretraining
  pretrain:             # DINO self-distillation on the clips' target images, once, cached
    clips: ${paths.clips}
    steps: 600
    batch: 32
    lr: 5.0e-4
    weight_decay: 0.04
    warmup_steps: 60
    out_dim: 1024
    head_hidden: 256
    bottleneck: 64
    student_temp: 0.1
    teacher_temp: 0.04
    centering: ema        # ema (DINO) | sinkhorn (DINOv2/v3)
    center_momentum: 0.9
    momentum: 0.99
    freeze_last_layer_steps: 30
    ibot_weight: 1.0      # masked-patch distillation: trains the patch tokens
    mask_ratio: [0.1, 0.5]
    koleo_weight: 0.1
    local_crops: 4
    local_size: 32
    global_scale: [0.5, 1.0]
    local_scale: [0.1, 0.4]
    rotate_deg: 15.0
    max_images: 4000
    holdout: 0.2
    seed: 0
