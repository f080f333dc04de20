"""The fast inference form of a SCADC network: same outputs (to float32 rounding), fewer operations.

:func:`optimize_for_inference` returns a new module and leaves its input untouched (as
:func:`ssma.inference.optimize_for_inference` does):

* every BatchNorm (eval statistics) is folded into the convolution before it (also the transposed ones);
* each head's three 1x1 convolutions, linear with nothing between them, become one 1x1 convolution;
* weights and the trunk's activations use ``torch.channels_last`` (faster oneDNN convolutions on CPU);
* it is inference-only: its ``train()`` raises.
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from scadc.blocks import ConvBN, Head
from scadc.model import SCADC


def fold_bn(conv: nn.Conv2d | nn.ConvTranspose2d, bn: nn.BatchNorm2d) -> nn.Module:
    """A convolution with bias equal to ``bn(conv(x))`` for BN in eval mode.

    Not :func:`torch.nn.utils.fusion.fuse_conv_bn_eval` (which ``ssma`` uses): torch multiplies by
    ``rsqrt(var + eps)`` where this divides by ``sqrt(var + eps)``, and the float32 rounding differs. The SCADC
    depth source runs this form, and on the demo's SCADC torch's fold changed 86 of 517,500 depth-PNG values (10
    frames) by one step (1/256 m), so the demo's maps and every figure downstream of them would move; this fold
    keeps them bit for bit.
    """
    scale = bn.weight.detach() / torch.sqrt(bn.running_var + bn.eps)
    bias = bn.bias.detach() - bn.running_mean * scale
    if conv.bias is not None:
        bias = bias + conv.bias.detach() * scale
    transposed = isinstance(conv, nn.ConvTranspose2d)
    kwargs = dict(stride=conv.stride, padding=conv.padding, dilation=conv.dilation, groups=conv.groups, bias=True)
    if transposed:
        if conv.groups != 1:
            raise ValueError("fold_bn: grouped transposed convolutions are not supported")
        new: nn.Module = nn.ConvTranspose2d(conv.in_channels, conv.out_channels, conv.kernel_size,
                                            output_padding=conv.output_padding, **kwargs)
        weight = conv.weight.detach() * scale.view(1, -1, 1, 1)
    else:
        new = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size, **kwargs)
        weight = conv.weight.detach() * scale.view(-1, 1, 1, 1)
    with torch.no_grad():
        new.weight.copy_(weight)
        new.bias.copy_(bias)
    return new


def _fold_conv_bn(block: ConvBN) -> nn.Sequential:
    conv, bn, *rest = list(block)
    return nn.Sequential(fold_bn(conv, bn), *rest)


def collapse_1x1(convs: list[nn.Conv2d]) -> nn.Conv2d:
    """One 1x1 convolution equal to a chain of 1x1 convolutions with bias and nothing between them."""
    weight = torch.eye(convs[0].in_channels)
    bias = torch.zeros(convs[0].in_channels)
    for c in convs:
        w = c.weight.detach()[:, :, 0, 0]
        weight = w @ weight
        bias = w @ bias + (c.bias.detach() if c.bias is not None else 0.0)
    out = nn.Conv2d(convs[0].in_channels, convs[-1].out_channels, 1)
    with torch.no_grad():
        out.weight.copy_(weight[:, :, None, None])
        out.bias.copy_(bias)
    return out


def _fold(module: nn.Module) -> None:
    for name, child in list(module.named_children()):
        if isinstance(child, Head):
            first, *linear = list(child)
            setattr(module, name, nn.Sequential(_fold_conv_bn(first), collapse_1x1(linear)))
        elif isinstance(child, ConvBN):
            setattr(module, name, _fold_conv_bn(child))
        else:
            _fold(child)


@torch.no_grad()
def optimize_for_inference(model: SCADC, channels_last: bool = True) -> SCADC:
    """A copy of ``model`` for fast inference (see the module doc); ``model`` is left untouched.

    The copy is in eval mode, BN folded, heads collapsed, optionally channels_last, its parameters without
    gradients (its BN statistics are baked in), and inference-only: its ``train()`` raises.
    """
    fast = copy.deepcopy(model).eval()
    _fold(fast)
    if channels_last:
        fast = fast.to(memory_format=torch.channels_last)
        fast.channels_last = True
    for p in fast.parameters():
        p.requires_grad_(False)
    fast.inference_only = True
    return fast
