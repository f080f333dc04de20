# Stage 2 on KITTI: SSMA from the two stage-1 experts, new fusion and decoder, lr 1e-4 for 100k iterations
# (ten times below stage 1). experts: frozen is the released protocol; experts=finetune with expert_lr_scale 0.1
# the published one.
base: adapnet_rgb_kitti.yaml
train:
  steps: 100000
  lr: 0.0001
  output_dir: runs/ssma_kitti
model:
  arch: ssma
data:
  depth_source: sgbm
fusion:
  rgb_checkpoint: runs/adapnet_rgb_kitti/checkpoints/best.pt
  depth_checkpoint: runs/adapnet_depth_kitti/checkpoints/best.pt
  experts: frozen
  expert_lr_scale: 0.1
  decoder_init: none         # rgb: the fused decoder starts from the RGB expert's (a deviation; none as released)
  second_input: depth        # rgb: the second branch reads the image (two RGB experts, no depth: the control)
