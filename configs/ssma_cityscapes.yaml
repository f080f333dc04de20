# Stage 2 on Cityscapes: SSMA from the two Cityscapes experts (adapnet_rgb_cityscapes, adapnet_depth_cityscapes).
base: adapnet_rgb_kitti.yaml
train:
  steps: 100000
  lr: 0.0001
  output_dir: runs/ssma_cityscapes
model:
  arch: ssma
  aspp_rates: [6, 12, 18]
data:
  root: cs_rgbd
  depth_source: cityscapes
depth:
  hha_camera_height: 1.22
augment:
  scale: [0.5, 1.5]
  val_size: [384, 768]
fusion:
  rgb_checkpoint: runs/adapnet_rgb_cityscapes/checkpoints/best.pt
  depth_checkpoint: runs/adapnet_depth_cityscapes/checkpoints/best.pt
  experts: frozen
  expert_lr_scale: 0.1
  decoder_init: none         # rgb: the fused decoder starts from the RGB expert's (a deviation; none as released)
  second_input: depth        # rgb: the second branch reads the image (two RGB experts, no depth: the control)
