# World targets: frozen DINOv3 features (CLS + patch tokens, registers dropped) of the future
# BEV frames warped into the current ego frame (the paper's default). Keys, types and
# defaults come from dinov3_schema (deepsight.targets.config: ViewConfig's view keys,
# DinoV3EncoderConfig under `encoder`, with its DinoPretrainConfig under `encoder.pretrain`);
# this file sets only what differs. The embedded default: 64 px, 4 x 4 patches, T = 17,
# D = 128; real weights: encoder.pretrained=/local/dinov3-vitl16 encoder.image_size=256.
defaults:
  - dinov3_schema
  - _self_
encoder:
  pretrain:             # DINO self-distillation on the clips' target images, once, cached
    clips: ${paths.clips}
