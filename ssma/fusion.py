"""SSMA fusion: self-supervised model adaptation blocks at the eASPP outputs and at both skips."""

from __future__ import annotations

import torch
from torch import nn

from ssma.encoder import EncoderFeatures
from ssma.layers import ConvBN


class SSMABlock(nn.Module):
    """One SSMA block on ``X = concat(X_a, X_b)`` (``2C`` channels).

    ``s = sigmoid(conv3x3(ReLU(conv3x3(X, 2C -> 2C/eta)), 2C/eta -> 2C))`` (both convs with bias), ``X' = s * X``
    (a weight per pixel and channel, no pooling), then ``project`` maps ``X'`` to ``C`` channels.

    Tensor contract: ``forward(a [B, C, h, w], b [B, C, h, w]) -> [B, C, h, w]``.

    Args:
        channels: C. eta: bottleneck reduction (16 at the eASPP, 6 at the skips).
        project: the output projection (eASPP: 1x1 conv + BN; skips: 3x3 conv with bias, no BN).
    """

    def __init__(self, channels: int, eta: int, project: nn.Module) -> None:
        super().__init__()
        both, inner = 2 * channels, max(1, 2 * channels // eta)
        self.excite = nn.Sequential(nn.Conv2d(both, inner, 3, padding=1), nn.ReLU(inplace=True),
                                    nn.Conv2d(inner, both, 3, padding=1), nn.Sigmoid())
        self.project = project

    def forward(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        x = torch.cat((a, b), dim=1)
        return self.project(x * self.excite(x))


class SSMAFusion(nn.Module):
    """The three SSMA blocks: ``aspp`` (eta 16, 1x1 conv + BN), ``skip_8`` and ``skip_4`` (eta 6, 3x3 conv with
    bias). ``forward(rgb: EncoderFeatures, depth: EncoderFeatures) -> EncoderFeatures`` (fused, same widths).

    Args:
        channels: eASPP width (256). skip_channels: skip width (24). eta_aspp, eta_skip: the reductions.
    """

    def __init__(self, channels: int = 256, skip_channels: int = 24, eta_aspp: int = 16, eta_skip: int = 6) -> None:
        super().__init__()
        self.aspp = SSMABlock(channels, eta_aspp, ConvBN(2 * channels, channels, 1, relu=False))
        self.skip_8 = SSMABlock(skip_channels, eta_skip, nn.Conv2d(2 * skip_channels, skip_channels, 3, padding=1))
        self.skip_4 = SSMABlock(skip_channels, eta_skip, nn.Conv2d(2 * skip_channels, skip_channels, 3, padding=1))

    def forward(self, rgb: EncoderFeatures, depth: EncoderFeatures) -> EncoderFeatures:
        return EncoderFeatures(self.aspp(rgb.aspp, depth.aspp), self.skip_8(rgb.skip_8, depth.skip_8),
                               self.skip_4(rgb.skip_4, depth.skip_4))
