# The engine's toy regression task (depthseg train-toy): a complete config, every key listed.
train:
  steps: 200
  epochs: 1
  batch_size: 16            # global: split over the processes of a torchrun run
  lr: 0.05
  optimizer: sgd
  momentum: 0.9
  nesterov: false
  weight_decay: 0.0005
  betas: [0.9, 0.999]
  eps: 1.0e-08
  schedule: poly
  poly_power: 0.9
  step_gamma: 0.9
  step_every: 0
  step_every_epochs: 0
  warmup_steps: 0
  warmup_factor: 0.001
  grad_clip: 1.0
  amp: none
  sync_bn: false
  find_unused_parameters: false
  device: auto
  deterministic: false
  seed: 0
  workers: 0
  output_dir: runs/toy
  checkpoint_every: 50
  keep_last: 2
  val_every: 50
  monitor: val/rmse        # checkpoints/best.pt: the lowest validation RMSE (empty = off)
  monitor_mode: min
  log_every: 10
  tensorboard: true
  progress: true
toy:
  samples: 64
  val_samples: 32
  inputs: 4
  hidden: 8
  norm: batch
  dropout: 0.0
  jitter: 0.05
  data_seed: 1234
  nan_at_step: 0
