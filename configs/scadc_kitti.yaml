# SCADC on KITTI Depth Completion with the released hyper-parameters (depthseg train-depth): a complete config.
# Inputs: depth/<data.stereo>/ and depth/<data.lidar>/ of an import-dc dataset (the paper: PSMNet and SSDC maps).
# The model section is the released network (load_official_checkpoint's architecture).
train:
  steps: 0
  epochs: 400
  batch_size: 4             # global: split over the processes of a torchrun run
  lr: 0.001
  optimizer: sgd
  momentum: 0.9
  nesterov: false
  weight_decay: 0.0005
  betas: [0.9, 0.999]
  eps: 1.0e-08
  schedule: step            # lr x 0.9 every 100 epochs, as released
  poly_power: 0.9
  step_gamma: 0.9
  step_every: 0
  step_every_epochs: 100
  warmup_steps: 0
  warmup_factor: 0.001
  grad_clip: 0.0
  amp: none
  sync_bn: false
  find_unused_parameters: false
  device: auto
  deterministic: false
  seed: 0
  workers: 4
  output_dir: runs/scadc_kitti
  checkpoint_every: 5000
  keep_last: 2
  val_every: 20000
  monitor: val/rmse/lower    # checkpoints/best.pt: the lowest lower-scene validation RMSE
  monitor_mode: min
  log_every: 50
  tensorboard: true
  progress: true
model:
  width: 32
  apc_width: 64
  stages: 3
  sparsity_normalised: false
  confidence: softmax       # released: two channels, softmax (its trained branch is dead, see the README)
  confidence_prior: 0.5
  residual_heads: false
  guide_sigma: 0.6          # released; the paper's description needs about 0.85
  confidence_loss: masked   # released; the paper's Lc runs over all pixels
  confidence_loss_weight: 1.0   # released and the paper
  fill_holes: true              # not released: a no-op for dense PSMNet maps; SGBM's holes take the lidar value
data:
  root: data/kitti_dc
  stereo: psmnet
  lidar: ssdc
  target: groundtruth
  train_split: train
  val_split: val
  resize: [0, 0]
  crop: [352, 1216]
  crop_anchor: bottom-centre  # the released code crops bottom-left
  scale_min: 1.0
  scale_max: 1.5
  rotate_deg: 5.0
  flip: true
  max_input_depth: 0.0
  max_target_depth: 0.0
  max_frames: 0
post:
  recalibrate_bn: false
