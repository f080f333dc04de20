"""The efficient atrous spatial pyramid pooling (eASPP) of AdapNet++."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F  # noqa: N812 (the PyTorch convention)
from torch import nn

from ssma.layers import ConvBN


class EASPP(nn.Module):
    """eASPP: a 1x1 branch, three cascaded atrous branches and image pooling, concatenated and projected.

    Each atrous branch is 1x1 to ``mid`` channels, two 3x3 convs at the branch's rate, 1x1 back to ``channels``
    (every conv bias-free + BN + ReLU). The pooling branch is a global average pool, 1x1 to ``channels`` + BN +
    ReLU, broadcast back (an upsampling of a 1x1 map). The concatenation (``5 * channels``) is projected to
    ``channels`` by a 1x1 conv + BN without ReLU. In training the pooling branch's BatchNorm sees one value per
    image and channel, so training needs batches of at least 2 (as the original).

    Tensor contract: ``[B, in_channels, h, w] -> [B, channels, h, w]``.

    Args:
        in_channels: channels of block 4 (2048 for ResNet-50). channels: output and branch width (256).
        mid: inner width of the atrous branches (64). rates: the three dilation rates (3, 6, 12; the
            Cityscapes models of the release: 6, 12, 18).
    """

    def __init__(self, in_channels: int, channels: int = 256, mid: int = 64,
                 rates: Sequence[int] = (3, 6, 12)) -> None:
        super().__init__()
        if len(rates) != 3:
            raise ValueError(f"eASPP takes three rates, not {tuple(rates)}")
        self.rates = tuple(rates)
        self.out_channels = channels
        self.conv1x1 = ConvBN(in_channels, channels, 1)
        self.branches = nn.ModuleList(
            nn.Sequential(ConvBN(in_channels, mid, 1), ConvBN(mid, mid, 3, rate), ConvBN(mid, mid, 3, rate),
                          ConvBN(mid, channels, 1))
            for rate in rates)
        self.pool = ConvBN(in_channels, channels, 1)
        self.project = ConvBN(5 * channels, channels, 1, relu=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pooled = self.pool(F.adaptive_avg_pool2d(x, 1)).expand(-1, -1, x.shape[2], x.shape[3])
        parts = [self.conv1x1(x), *(branch(x) for branch in self.branches), pooled]
        return self.project(torch.cat(parts, dim=1))
