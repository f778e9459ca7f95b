# @package _global_
# size=paper with world=dinov3: the real DINOv3-ViT-L/16 from a local folder (mandatory).
world:
  encoder:
    pretrained: ${required:'world.encoder.pretrained=/path/to/dinov3-vitl16 (a local folder)'}
