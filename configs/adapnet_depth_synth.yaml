# Stage 1 CPU preset on the synthetic world: AdapNet++ on the HHA of the SGBM depth (`make demo` computes it).
base: adapnet_rgb_synth.yaml
train:
  output_dir: runs/adapnet_depth_synth
model:
  input: depth
data:
  depth_source: sgbm
