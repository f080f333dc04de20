"""Stage 3: SCADC feeding SSMA as one network, trained end to end (the multi-task system the SCADC paper stops
short of).

``SCADCSSMA(rgb, stereo, lidar, sparse)``: SCADC completes the depth from a stereo map, a lidar-completion map and
the sparse lidar; the prediction is encoded *inside* the graph (:func:`depthseg.encodings.encode_torch`, ``jet``
or one-channel ``depth``: differentiable; HHA is not) and fed with the RGB image to SSMA. The segmentation loss
therefore reaches SCADC's weights, and a weighted SCADC loss keeps its depth metric. This is the one place the
depth input is not :func:`depthseg.encodings.depth_input`: it is the same encoding, computed by torch.
"""

from __future__ import annotations

import torch
from torch import nn

from depthseg.encodings import DepthEncoding, encode_torch


class SCADCSSMA(nn.Module):
    """SCADC -> differentiable depth encoding -> SSMA.

    Args:
        scadc: a :class:`scadc.SCADC`. segmenter: a :class:`ssma.SSMA` whose depth encoder takes
            ``encoding.channels`` channels. encoding: ``jet`` or ``depth``.

    ``forward`` returns SSMA's dict (``out``; ``aux_4``, ``aux_8`` in training) plus ``depth`` (SCADC's prediction,
    ``[B, 1, H, W]`` metres) and, in training mode, ``scadc`` (the :class:`scadc.SCADCOutput` for its loss).
    """

    def __init__(self, scadc: nn.Module, segmenter: nn.Module, encoding: DepthEncoding) -> None:
        super().__init__()
        if not encoding.differentiable:
            raise ValueError(f"stage 3 needs a differentiable depth encoding (jet or depth), got {encoding.name}")
        self.scadc = scadc
        self.ssma = segmenter
        self.encoding = encoding

    def forward(self, rgb: torch.Tensor, stereo: torch.Tensor, lidar: torch.Tensor,
                sparse: torch.Tensor) -> dict:
        completion = self.scadc(stereo, lidar, sparse)
        out = dict(self.ssma(rgb, encode_torch(completion.depth, self.encoding)))
        out["depth"] = completion.depth
        if self.training:
            out["scadc"] = completion
        return out
