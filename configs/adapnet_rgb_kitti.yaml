# Stage 1 on KITTI (the match-raw output with `depthseg depth` maps): AdapNet++ on RGB, ResNet-50 from ImageNet,
# the released AdapNet++ schedule (Adam 1e-3, poly 0.9, batch 8, 384x768 crops, 150k iterations). A complete
# config: every key is listed (adapnet_depth_kitti.yaml and ssma_kitti.yaml take it as their base).
train:
  steps: 150000
  epochs: 1
  batch_size: 8              # global: split over the processes of a torchrun run
  lr: 0.001
  optimizer: adam
  momentum: 0.9
  nesterov: false
  weight_decay: 0.0          # the released code defines L2 regularisers but never adds them to the loss
  betas: [0.9, 0.999]
  eps: 1.0e-08
  schedule: poly
  poly_power: 0.9
  step_gamma: 0.1
  step_every: 0
  step_every_epochs: 0
  warmup_steps: 0
  warmup_factor: 0.001
  grad_clip: 0.0
  amp: bf16                  # CUDA only (off on CPU)
  sync_bn: true              # CUDA DDP only
  find_unused_parameters: false
  device: auto
  deterministic: false
  seed: 0
  workers: 6
  output_dir: runs/adapnet_rgb_kitti
  checkpoint_every: 2000
  keep_last: 2
  val_every: 2000
  monitor: val/miou
  monitor_mode: max
  log_every: 50
  tensorboard: true
  progress: true
model:
  arch: adapnet_pp
  input: rgb
  backbone: resnet50
  width: 1.0
  weights_backbone: imagenet
  rates: released
  aspp_rates: [3, 6, 12]
  dropout: 0.7
  num_classes: 19
  init_checkpoint: ""      # e.g. a Cityscapes pretraining's checkpoints/best.pt
data:
  root: kitti_rgbd
  train_split: train
  val_split: val
  depth_source: ""
depth:
  name: hha
  fill: ipbasic
  jet_mode: inverse
  jet_near: 4.0
  jet_far: 80.0
  hha_ground: camera
  hha_camera_height: 1.65    # KITTI's colour cameras above the road
  hha_gravity: estimate
  depth_scale: 20.0
augment:
  resize: 1.0
  scale: [0.75, 1.5]
  crop: [384, 768]
  flip: true
  photometric: true
  val_size: [384, 1248]      # every KITTI frame (at most 1242x376) padded to one size
loss:
  aux_weights: [0.6, 0.5]
  class_weights: []
fusion:
  rgb_checkpoint: ""
  depth_checkpoint: ""
  experts: frozen
  expert_lr_scale: 0.1
  decoder_init: none         # rgb: the fused decoder starts from the RGB expert's (a deviation; none as released)
  second_input: depth        # rgb: the second branch reads the image (two RGB experts, no depth: the control)
joint:                       # stage 3 (model.arch: scadc_ssma) only
  scadc_checkpoint: ""
  ssma_checkpoint: ""
  stereo: sgbm
  lidar: ipbasic
  depth_target: groundtruth
  depth_loss_weight: 0.1
  scadc:                     # the released SCADC architecture
    width: 32
    apc_width: 64
    stages: 3
    sparsity_normalised: false
    confidence: softmax
    confidence_prior: 0.5
    residual_heads: false
    guide_sigma: 0.6
    confidence_loss: masked
    confidence_loss_weight: 1.0
    fill_holes: true           # a no-op for dense inputs; SGBM's holes take the lidar map's value
