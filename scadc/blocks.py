"""Building blocks of SCADC: the sparsity-attentional convolution, conv+BN units, the hourglass and the head.

Tensor contracts (B = batch):

* :class:`SAConv` takes ``(x [B,C,H,W], m [B,1,H,W] float 0/1)`` and returns ``(y [B,C',H,W], m' [B,1,H,W])``
  with the mask dilated by a 3x3 max-pool.
* :class:`Hourglass` at width ``c`` maps ``[B,c,H,W]`` to ``[B,c,H,W]`` through ``2c`` channels at H/2 and H/4
  (H and W divisible by 4).
* :class:`Head` maps ``[B,c,H,W]`` features to ``[B,1,H,W]`` (metres, or a correction in metres).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812 (the PyTorch convention)
from torch import nn


class SAConv(nn.Module):
    """Sparsity-attentional convolution: ``y = conv3x3(x * m) [* 9 / sum_3x3(m)] + b``, then ReLU.

    The convolution is bias-free; ``b`` is a separate per-channel parameter added at every pixel (the official
    layout). The mask is dilated by a 3x3 max-pool (stride 1) for the next layer. The official code computes the
    sparsity normaliser ``9 / sum_3x3(m)`` and never applies it; ``normalise=True`` applies it (zero where the
    window holds no valid pixel).

    Without the normaliser ``b`` is passed to the convolution (oneDNN adds it in the kernel) and the ReLU works in
    place: at full resolution and 64 channels every separate pass allocates a fresh 110 MB buffer, which glibc maps
    from the kernel and returns at each free, so these passes cost page faults more than arithmetic (the outputs
    are the same, bit for bit; ``tests/test_scadc_blocks.py``).

    Args:
        in_channels, out_channels: channel counts.
        normalise: apply the sparsity normaliser.
        relu: ReLU after the bias (the official network has it after every SAConv, also the last one).
    """

    def __init__(self, in_channels: int, out_channels: int, normalise: bool = False, relu: bool = True) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, 3, padding=1, bias=False)
        self.bias = nn.Parameter(torch.zeros(out_channels))
        self.normalise = normalise
        self.relu = relu
        nn.init.kaiming_normal_(self.conv.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor, m: torch.Tensor,
                consume_input: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """``consume_input``: ``x`` is a temporary the caller no longer needs; it is masked in place when autograd is
        not recording (the same values, one full-resolution buffer fewer)."""
        masked = x.mul_(m) if consume_input and not torch.is_grad_enabled() else x * m
        if self.normalise:
            count = F.avg_pool2d(m, 3, stride=1, padding=1, count_include_pad=True) * 9.0
            y = self.conv(masked).mul_(9.0 / count.clamp(min=1.0))  # y is 0 where the window is empty
            y = y.add_(self.bias.view(1, -1, 1, 1))
        else:  # the bias inside the convolution: no separate pass over the output
            y = F.conv2d(masked, self.conv.weight, self.bias, padding=1)
        if self.relu:
            y = y.relu_()
        return y, F.max_pool2d(m, 3, stride=1, padding=1)


class ConvBN(nn.Sequential):
    """``conv3x3 (bias-free) -> BatchNorm [-> ReLU]``; ``transposed`` doubles H and W (stride 2, output_padding 1)."""

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1, relu: bool = True,
                 transposed: bool = False) -> None:
        if transposed:
            conv = nn.ConvTranspose2d(in_channels, out_channels, 3, stride=2, padding=1, output_padding=1,
                                      bias=False)
        else:
            conv = nn.Conv2d(in_channels, out_channels, 3, stride=stride, padding=1, bias=False)
        layers = [conv, nn.BatchNorm2d(out_channels)]
        if relu:
            layers.append(nn.ReLU(inplace=True))
        super().__init__(*layers)


class Hourglass(nn.Module):
    """One encoder-decoder of the stacked hourglass (PSMNet's ``hourglass`` at 2 strides, as in SCADC).

    ``forward(x, presqu, postsqu)`` returns ``(out, pre, post)``: ``pre`` (H/2) and ``post`` (H/2) feed the next
    hourglass; ``out`` (H) has no final ReLU. The sums and ReLUs work in place on the fresh outputs of the
    convolutions (BatchNorm's and the convolutions' backward passes do not read their outputs).

    Args:
        width: channels at full resolution; ``2 * width`` inside.
    """

    def __init__(self, width: int) -> None:
        super().__init__()
        inner = 2 * width
        self.down1 = ConvBN(width, inner, stride=2)
        self.pre = ConvBN(inner, inner, relu=False)
        self.down2 = ConvBN(inner, inner, stride=2)
        self.mid = ConvBN(inner, inner)
        self.up1 = ConvBN(inner, inner, relu=False, transposed=True)
        self.up2 = ConvBN(inner, width, relu=False, transposed=True)

    def forward(self, x: torch.Tensor, presqu: torch.Tensor | None = None,
                postsqu: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        pre = self.pre(self.down1(x))
        pre = (pre + postsqu).relu_() if postsqu is not None else pre.relu_()
        b = self.mid(self.down2(pre))
        post = self.up1(b).add_(presqu if presqu is not None else pre).relu_()
        return self.up2(post), pre, post


class Head(nn.Sequential):
    """``ReLU(BN(conv3x3 c->c))`` then three 1x1 convolutions with bias ``c->c->c->1`` and no activation between
    them (the official ``classif``); :func:`scadc.inference.optimize_for_inference` collapses the three into one.

    Args:
        width: input channels.
        zero_init: zero the last 1x1 convolution (residual heads start at a zero correction).
    """

    def __init__(self, width: int, zero_init: bool = False) -> None:
        super().__init__(
            ConvBN(width, width),
            nn.Conv2d(width, width, 1),
            nn.Conv2d(width, width, 1),
            nn.Conv2d(width, 1, 1),
        )
        if zero_init:
            nn.init.zeros_(self[-1].weight)
            nn.init.zeros_(self[-1].bias)
