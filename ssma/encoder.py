"""The AdapNet++ encoder: ResNet body + eASPP + the two 24-channel skip projections (one SSMA "expert")."""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn

from ssma.backbone import ResNetBody
from ssma.easpp import EASPP
from ssma.layers import ConvBN


class EncoderFeatures(NamedTuple):
    """What the decoder (or the SSMA fusion) takes from an encoder.

    Attributes:
        aspp: ``[B, out_channels, H/16, W/16]`` eASPP output.
        skip_8: ``[B, skip_channels, H/8, W/8]`` projection of block 2's output.
        skip_4: ``[B, skip_channels, H/4, W/4]`` projection of block 1's output.
    """

    aspp: torch.Tensor
    skip_8: torch.Tensor
    skip_4: torch.Tensor


class Encoder(nn.Module):
    """Body, eASPP and skips. The skips are a 1x1 conv + BN (no ReLU) to ``skip_channels`` on blocks 1 and 2.

    Tensor contract: ``forward(x [B, C, H, W])`` with H, W multiples of 16 -> :class:`EncoderFeatures`.
    ``out_channels`` and ``skip_channels`` publish the feature widths, ``strides = (16, 8, 4)`` their strides.

    Args:
        body: a :class:`~ssma.backbone.ResNetBody` (``channels`` gives the widths of its blocks).
        aspp: an :class:`~ssma.easpp.EASPP` on block 4. skip_channels: width of both skips (24).
    """

    strides = (16, 8, 4)

    def __init__(self, body: ResNetBody, aspp: EASPP, skip_channels: int = 24) -> None:
        super().__init__()
        self.body = body
        self.aspp = aspp
        self.skip_8 = ConvBN(body.channels[1], skip_channels, 1, relu=False)
        self.skip_4 = ConvBN(body.channels[0], skip_channels, 1, relu=False)
        self.out_channels = aspp.out_channels
        self.skip_channels = skip_channels

    def forward(self, x: torch.Tensor) -> EncoderFeatures:
        c1, c2, _, c4 = self.body(x)
        return EncoderFeatures(self.aspp(c4), self.skip_8(c2), self.skip_4(c1))
