"""Semantic segmentation: datasets, training tasks, evaluation."""
