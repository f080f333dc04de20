"""Semantic segmentation on the dataset layout: the segmenters (``architectures``: AdapNet++, SSMA, SCADC + SSMA, one
object each), the checkpoint loader (``checkpoint``), samples and joint augmentation, losses, the training task of
stages 1 to 3, metrics, evaluation, inference, prediction and the ONNX export specs."""
