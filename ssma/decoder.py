"""The AdapNet++ decoder (two x2 stages with skips, a x4 output stage) and its two auxiliary heads; with
``gated=True`` the SSMA decoder, which gates each fused skip by the decoder's features first."""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812 (the PyTorch convention)
from torch import nn

from ssma.layers import ConvBN, UpBN


class SkipGate(nn.Sequential):
    """SSMA's skip gate: ``ReLU(BN(conv1x1(GAP(up))))``, one weight per image and skip channel
    (``[B, channels, h, w] -> [B, skip_channels, 1, 1]``)."""

    def __init__(self, channels: int, skip_channels: int) -> None:
        super().__init__(nn.AdaptiveAvgPool2d(1), ConvBN(channels, skip_channels, 1))


class Decoder(nn.Module):
    """Upsample x2 (transposed conv 4x4 + BN), concatenate the 1/8 skip, two 3x3 convs (+BN+ReLU); the same at
    1/4; 1x1 to the classes (+BN+ReLU); transposed conv 8x8 stride 4 + BN to full resolution.

    The auxiliary heads (1x1 conv + BN to the classes) act on the two x2 upsamplings; their logits are resized
    bilinearly to the output size and returned only in training.

    Tensor contract: ``forward(aspp [B, C, h, w], skip_8 [B, S, 2h, 2w], skip_4 [B, S, 4h, 4w])`` ->
    ``{"out": [B, classes, 16h, 16w]}`` plus ``"aux_4"``, ``"aux_8"`` (same shape) in training.

    Args:
        in_channels: eASPP width (C). skip_channels: skip width (S). num_classes: classes.
        channels: decoder width (256). gated: gate each skip by :class:`SkipGate` (SSMA).
    """

    def __init__(self, in_channels: int, skip_channels: int, num_classes: int, channels: int = 256,
                 gated: bool = False) -> None:
        super().__init__()
        self.up_8 = UpBN(in_channels, channels, 2)
        self.aux_8 = ConvBN(channels, num_classes, 1, relu=False)
        self.fuse_8 = nn.Sequential(ConvBN(channels + skip_channels, channels, 3), ConvBN(channels, channels, 3))
        self.up_4 = UpBN(channels, channels, 2)
        self.aux_4 = ConvBN(channels, num_classes, 1, relu=False)
        self.fuse_4 = nn.Sequential(ConvBN(channels + skip_channels, channels, 3), ConvBN(channels, channels, 3))
        self.classifier = ConvBN(channels, num_classes, 1)
        self.up_out = UpBN(num_classes, num_classes, 4)
        self.gated = gated
        if gated:
            self.gate_8 = SkipGate(channels, skip_channels)
            self.gate_4 = SkipGate(channels, skip_channels)

    def forward(self, aspp: torch.Tensor, skip_8: torch.Tensor, skip_4: torch.Tensor) -> dict[str, torch.Tensor]:
        up8 = self.up_8(aspp)
        if self.gated:
            skip_8 = skip_8 * self.gate_8(up8)
        x = self.fuse_8(torch.cat((up8, skip_8), dim=1))
        up4 = self.up_4(x)
        if self.gated:
            skip_4 = skip_4 * self.gate_4(up4)
        x = self.fuse_4(torch.cat((up4, skip_4), dim=1))
        out = {"out": self.up_out(self.classifier(x))}
        if self.training:
            size = out["out"].shape[-2:]
            out["aux_4"] = F.interpolate(self.aux_4(up4), size=size, mode="bilinear", align_corners=False)
            out["aux_8"] = F.interpolate(self.aux_8(up8), size=size, mode="bilinear", align_corners=False)
        return out
