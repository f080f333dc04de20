# Stage 1 pretraining on Cityscapes as the SSMA authors did (768x384: `depthseg import-cityscapes --root CITYSCAPES
# --out cs_rgbd --width 768`): AdapNet++ on RGB, ResNet-50 from ImageNet, the released schedule, eASPP rates
# 6/12/18 of the 19-class Cityscapes models.
base: adapnet_rgb_kitti.yaml
train:
  output_dir: runs/adapnet_rgb_cityscapes
model:
  aspp_rates: [6, 12, 18]
data:
  root: cs_rgbd
depth:
  hha_camera_height: 1.22    # Cityscapes' camera above the road (camera JSON extrinsic z)
augment:
  scale: [0.5, 1.5]
  val_size: [384, 768]
