# Stage 1 on KITTI: AdapNet++ on the HHA of a depth source (data.depth_source=sgbm|ipbasic|scadc|...; depth.name=jet
# for JET), ResNet-50 from ImageNet as the authors initialised their depth experts.
base: adapnet_rgb_kitti.yaml
train:
  output_dir: runs/adapnet_depth_kitti
model:
  input: depth
data:
  depth_source: sgbm
