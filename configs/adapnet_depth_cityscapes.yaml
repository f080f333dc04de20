# Stage 1 pretraining on Cityscapes: AdapNet++ on the HHA of the Cityscapes disparity (depth source `cityscapes`,
# written by import-cityscapes).
base: adapnet_rgb_kitti.yaml
train:
  output_dir: runs/adapnet_depth_cityscapes
model:
  input: depth
  aspp_rates: [6, 12, 18]
data:
  root: cs_rgbd
  depth_source: cityscapes
depth:
  hha_camera_height: 1.22
augment:
  scale: [0.5, 1.5]
  val_size: [384, 768]
