# Stage 3 CPU preset on the synthetic world: SCADC (a slim one: width 8) feeding SSMA, end to end, the SCADC
# depth encoded as JET inside the network; segmentation loss + 0.1 x SCADC's loss against the dense ground truth.
# Start it from a SCADC and a stage-2 SSMA trained on JET (joint.scadc_checkpoint, joint.ssma_checkpoint).
base: adapnet_rgb_synth.yaml
train:
  steps: 100
  lr: 0.0005
  output_dir: runs/scadc_ssma_synth
model:
  arch: scadc_ssma
depth:
  name: jet
joint:
  scadc_checkpoint: ""
  ssma_checkpoint: ""
  depth_target: dense
  scadc:
    width: 8
    apc_width: 16
    stages: 1
