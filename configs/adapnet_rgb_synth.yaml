# Stage 1 CPU preset on the synthetic world (`make demo` writes runs/demo/rgbd): AdapNet++ on RGB, a slim
# ResNet-18 (width 0.25), ~128x416 inputs, 100 steps (3 min 44 s on the shared 2-core machine at load 3 to 5,
# val/miou 0.31). A complete config: every key is listed (the other *_synth.yaml files take it as their base).
train:
  steps: 100
  epochs: 1
  batch_size: 2
  lr: 0.002
  optimizer: adam
  momentum: 0.9
  nesterov: false
  weight_decay: 0.0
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
  amp: none
  sync_bn: false
  find_unused_parameters: false
  device: auto
  deterministic: false
  seed: 0
  workers: 1
  output_dir: runs/adapnet_rgb_synth
  checkpoint_every: 50
  keep_last: 1
  val_every: 50
  monitor: val/miou          # checkpoints/best.pt: the best validation mIoU
  monitor_mode: max
  log_every: 10
  tensorboard: false
  progress: true
model:
  arch: adapnet_pp
  input: rgb
  backbone: resnet18
  width: 0.25
  weights_backbone: none
  rates: released
  aspp_rates: [3, 6, 12]
  dropout: 0.3
  num_classes: 19
  init_checkpoint: ""      # e.g. a Cityscapes pretraining's checkpoints/best.pt
data:
  root: runs/demo/rgbd
  train_split: train
  val_split: val
  depth_source: ""
depth:                       # read only by depth and RGB-D models
  name: hha
  fill: ipbasic
  jet_mode: inverse
  jet_near: 4.0
  jet_far: 80.0
  hha_ground: camera
  hha_camera_height: 1.66    # the synthetic rig's cameras
  hha_gravity: estimate
  depth_scale: 20.0
augment:
  resize: 0.35               # 1242x375 -> 435x131
  scale: [0.85, 1.25]
  crop: [128, 416]
  flip: true
  photometric: true
  val_size: [128, 432]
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
  depth_target: dense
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
