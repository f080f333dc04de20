"""Depth encodings for the segmenter's depth expert: ``jet``, ``hha`` and ``depth`` (numpy/OpenCV, vectorised).

The public entry point is :func:`depth_input` (dataset frame + depth source + encoding -> network input);
:func:`encode_depth` does the same for a depth map and K that are not in a dataset.
"""

from depthseg.encodings.encoding import (
    ENCODINGS,
    IMAGENET_MEAN,
    IMAGENET_STD,
    DepthEncoding,
    encode,
    encode_torch,
    normalise_rgb,
    prepare,
)
from depthseg.encodings.hha import HHA_DRIVING, HHA_INDOOR, HHAParams, hha
from depthseg.encodings.jet import jet, jet_inverse
from depthseg.encodings.network_input import depth_input, frame_intrinsics, read_source_depth


def encode_depth(depth, K, encoding: DepthEncoding | str = "hha"):
    """``[C, H, W] float32`` network input of a depth map (``[H, W]`` metres) and its K: fill, then encode."""
    encoding = DepthEncoding(name=encoding) if isinstance(encoding, str) else encoding
    return encode(prepare(depth, encoding), K, encoding)


__all__ = ["ENCODINGS", "HHA_DRIVING", "HHA_INDOOR", "IMAGENET_MEAN", "IMAGENET_STD", "DepthEncoding", "HHAParams",
           "depth_input", "encode", "encode_depth", "encode_torch", "frame_intrinsics", "hha", "jet", "jet_inverse",
           "normalise_rgb", "prepare", "read_source_depth"]
