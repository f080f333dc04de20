# Stage 2 CPU preset on the synthetic world: SSMA from the two synthetic experts (train them first with
# adapnet_rgb_synth.yaml and adapnet_depth_synth.yaml), experts frozen as in the released code; the fused decoder starts
# from the RGB expert's (a deviation: on the demo world's val drives, 300 fusion steps from 600-step experts gave
# 51.0 val mIoU from scratch, below the 55.9 of its RGB expert, and 59.3 from the RGB decoder).
base: adapnet_rgb_synth.yaml
train:
  steps: 100
  lr: 0.003                  # the new decoder and fusion, experts frozen (tried 0.001: below the RGB expert in 300 steps)
  output_dir: runs/ssma_synth
model:
  arch: ssma
data:
  depth_source: sgbm
fusion:
  rgb_checkpoint: runs/adapnet_rgb_synth/checkpoints/best.pt
  depth_checkpoint: runs/adapnet_depth_synth/checkpoints/best.pt
  experts: frozen
  decoder_init: rgb
