"""Predict segmentations of new images with a trained segmenter (placeholder, completed below)."""
HELP = "segment new images with a trained checkpoint"


def add_arguments(p):
    pass


def run(args):
    return 0
