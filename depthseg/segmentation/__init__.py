"""Semantic segmentation on the dataset layout: samples and joint augmentation, losses, the training tasks of
stages 1 to 3 (AdapNet++, SSMA, SCADC + SSMA), the model builder from a config or checkpoint, and train-seg."""
