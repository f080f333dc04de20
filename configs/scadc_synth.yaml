# SCADC CPU preset for the synthetic world (depthseg train-depth): learns in a few minutes on 2 cores.
# Deviations from the released network and recipe, each measured in the README's SCADC section: residual heads
# (start at the fused input D_f), a one-channel sigmoid confidence with the sparsity normaliser, Lc over all pixels (the
# paper's form; the release masks it) weighted 100,
# SGBM's holes filled from the lidar map, targets beyond 80 m unscored, gradient norm clipped at 100, poly schedule.
train:
  steps: 300
  epochs: 1
  batch_size: 4
  lr: 0.001
  optimizer: sgd
  momentum: 0.9
  nesterov: false
  weight_decay: 0.0005
  betas: [0.9, 0.999]
  eps: 1.0e-08
  schedule: poly            # lr -> 0: the last weights and BatchNorm statistics agree
  poly_power: 0.9
  step_gamma: 0.9
  step_every: 0
  step_every_epochs: 0
  warmup_steps: 0
  warmup_factor: 0.001
  grad_clip: 100.0          # SGBM outliers give gradient spikes that saturate the confidence
  amp: none
  sync_bn: false
  find_unused_parameters: false
  device: cpu
  deterministic: false
  seed: 0
  workers: 0
  output_dir: runs/scadc_synth
  checkpoint_every: 0
  keep_last: 1
  val_every: 150
  monitor: ""               # no best checkpoint (a short run keeps last.pt)
  monitor_mode: min
  log_every: 20
  tensorboard: false
  progress: true
model:
  width: 16
  apc_width: 16
  stages: 3
  sparsity_normalised: true
  confidence: sigmoid
  confidence_prior: 0.5
  residual_heads: true
  guide_sigma: 0.85
  confidence_loss: all       # the paper's Lc over every pixel: M_g = 0 above the lidar line routes stereo there (the
                             # only signal up there when the targets are lidar ground truth); masked = released
  confidence_loss_weight: 100.0   # Lc (values in [0, 1]) against depth terms in m^2
  fill_holes: true          # SGBM has holes: they take the lidar map's value (not 0 m)
data:
  root: runs/demo/rgbd
  stereo: sgbm
  lidar: ipbasic
  target: groundtruth       # the KITTI way: accumulated lidar ground truth, lower scene only (dense = an oracle)
  train_split: train
  val_split: val
  resize: [128, 416]        # whole frames, resized (nearest)
  crop: [128, 416]
  crop_anchor: bottom-centre
  scale_min: 1.0
  scale_max: 1.25
  rotate_deg: 0.0
  flip: true
  max_input_depth: 0.0
  max_target_depth: 80.0    # the 6 % of pixels beyond 50 m would dominate the loss
  max_frames: 0
post:
  recalibrate_bn: false          # true: also write checkpoints/recalibrated.pt (see the README)
