# depthseg run: the paper's experiment on real KITTI folders. A complete config: every key listed.
# Paths may also be given as overrides: depthseg run --config configs/kitti.yaml paths.raw=/data/kitti_raw
paths:
  semantics: data_semantics                   # KITTI Semantics (data_semantics.zip)
  raw: kitti_raw                              # KITTI Raw: <date>/<date>_drive_NNNN_sync and the date's calib files
  mapping: devkit/mapping/train_mapping.txt   # stereo/flow 2015 devkit (devkit_scene_flow.zip)
  depth_velodyne: data_depth_velodyne         # KITTI Depth Completion (data_depth_velodyne.zip)
  depth_annotated: data_depth_annotated       # KITTI Depth Completion (data_depth_annotated.zip)
  cityscapes: ""                              # Cityscapes root for RGB-D pretraining (empty = none)
  out: runs/kitti
stages:
  # SCADC's two inputs. The paper's: stereo: psmnet:checkpoint=weights/pretrained_model_KITTI2015.tar and
  # lidar: ssdc:checkpoint=weights/model_best.pth.tar (the released weights, see README: PSMNet's KITTI 2015 weights
  # were trained on all 200 KITTI Semantics frames); or maps computed elsewhere, external:psmnet_disp,kind=disparity.
  # The default needs no weights.
  stereo: sgbm
  lidar: ipbasic
  scadc: scadc_kitti.yaml                     # configs/ files (or paths)
  adapnet_rgb: adapnet_rgb_kitti.yaml
  adapnet_depth: adapnet_depth_kitti.yaml
  ssma: ssma_kitti.yaml
  adapnet_rgb_cityscapes: adapnet_rgb_cityscapes.yaml
  adapnet_depth_cityscapes: adapnet_depth_cityscapes.yaml
  seeds: [0]
launch:
  nproc_per_node: 1                           # processes of each training (torchrun --standalone)
  workers: 8                                  # processes of match-raw, import-dc and depth
