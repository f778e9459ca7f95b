# @package _global_
# size=paper: the paper's scale, for GPU machines (it does not fit this laptop): the real
# Qwen2.5-VL-3B from a local folder, DINOv3-ViT-L/16 targets (conf/size_world/paper_dinov3.yaml)
# and downloaded Bench2Drive clips, at the paper's learning rate (2e-5, Sec. 4.1; its
# appendix says 2e-4). The groups are chosen beside it (a size file cannot switch groups:
# table sweeps read it too), and the local paths have no default: a run without one stops
# when its config is resolved, naming the key.
#   python -m deepsight.train +ablation=full size=paper model=qwen2_5_vl_3b data=bench2drive trainer=ddp \
#     model.pretrained=/models/Qwen2.5-VL-3B-Instruct world.encoder.pretrained=/models/dinov3-vitl16 \
#     data.clips=/data/bench2drive
#   make sweeps SIZE=paper ARGS="'train_overrides=[model=qwen2_5_vl_3b,data=bench2drive,trainer=ddp,...]'"
model:
  pretrained: ${required:'model.pretrained=/path/to/Qwen2.5-VL-3B-Instruct (a local folder)'}
optim:
  lr: 2.0e-5
sweep:  # what this size changes in a table sweep (see conf/size/smoke.yaml); GPUs: not measured here
  size: paper
  seeds: 0,1,2
  cost_s: {train: null, dev10: null, eval: null, bench: null}
