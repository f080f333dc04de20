# Stage 3 on KITTI: the released SCADC feeding SSMA as one network, fine-tuned end to end (segmentation loss + 0.1 x
# SCADC's loss against the KITTI depth ground truth, where a frame has it), the SCADC depth encoded as JET inside
# the graph. Initialise from a trained SCADC (train-depth checkpoint or a converted official one) and a stage-2
# SSMA trained on JET of SCADC depth (ssma_kitti.yaml with data.depth_source=scadc depth.name=jet).
base: adapnet_rgb_kitti.yaml
train:
  steps: 20000
  lr: 0.00005
  batch_size: 4
  output_dir: runs/scadc_ssma_kitti
model:
  arch: scadc_ssma
depth:
  name: jet
augment:
  crop: [352, 768]
joint:
  scadc_checkpoint: runs/scadc_kitti/checkpoints/best.pt
  ssma_checkpoint: runs/ssma_kitti_scadc_jet/checkpoints/best.pt
