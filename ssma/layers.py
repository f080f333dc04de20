"""Small building blocks shared by the encoder, the decoder and the fusion: conv + BatchNorm (+ ReLU)."""

from __future__ import annotations

from torch import nn


class ConvBN(nn.Sequential):
    """``Conv2d`` (no bias) followed by ``BatchNorm2d`` and, with ``relu``, a ReLU.

    Args:
        in_channels, out_channels: channels. kernel_size: odd kernel size (padding keeps the size).
        dilation: dilation (the padding grows with it). relu: append a ReLU.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 1, dilation: int = 1,
                 relu: bool = True) -> None:
        layers: list[nn.Module] = [
            nn.Conv2d(in_channels, out_channels, kernel_size, padding=dilation * (kernel_size // 2),
                      dilation=dilation, bias=False),
            nn.BatchNorm2d(out_channels)]
        if relu:
            layers.append(nn.ReLU(inplace=True))
        super().__init__(*layers)


class UpBN(nn.Sequential):
    """``ConvTranspose2d`` (no bias) upsampling by ``factor`` (kernel ``2 * factor``) followed by ``BatchNorm2d``:
    an exact ``factor``-times larger output."""

    def __init__(self, in_channels: int, out_channels: int, factor: int) -> None:
        super().__init__(
            nn.ConvTranspose2d(in_channels, out_channels, 2 * factor, stride=factor, padding=factor // 2, bias=False),
            nn.BatchNorm2d(out_channels))


def scaled(channels: int, width: float) -> int:
    """``channels * width`` rounded to a multiple of 8 (at least 8); ``width=1`` keeps ``channels``."""
    if width == 1.0:
        return channels
    return max(8, int(round(channels * width / 8)) * 8)
