"""Inference-only rewrites that keep a model's outputs: BatchNorm folded into the preceding convolution."""

from __future__ import annotations

import torch
from torch import nn

from ssma.backbone import MultiscaleConv2d

_CONVS = (nn.Conv2d, nn.ConvTranspose2d, MultiscaleConv2d)
_PAIRS = (("conv1", "bn1"), ("conv2", "bn2"), ("conv3", "bn3"))


@torch.no_grad()
def fold_conv_bn(conv: nn.Module, bn: nn.BatchNorm2d) -> nn.Module:
    """``conv`` with ``bn`` (in eval mode: running statistics) folded into its weight and bias, in place.

    ``bn(conv(x)) = conv'(x)`` with ``w' = w * g / sqrt(var + eps)`` per output channel and
    ``b' = (b - mean) * g / sqrt(var + eps) + beta``. A transposed conv keeps its output channels in dim 1.
    """
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    shape = [1] * conv.weight.dim()
    if isinstance(conv, nn.ConvTranspose2d):
        if conv.groups != 1:
            raise ValueError("folding into a grouped transposed conv is not supported")
        shape[1] = -1
    else:
        shape[0] = -1
    conv.weight.mul_(scale.reshape(shape))
    bias = conv.bias if conv.bias is not None else torch.zeros_like(bn.running_mean)
    conv.bias = nn.Parameter((bias - bn.running_mean) * scale + bn.bias)
    return conv


def fold_batchnorm(model: nn.Module) -> int:
    """Fold every BatchNorm that directly follows a convolution into it and replace it by ``nn.Identity``.

    Recognised places: consecutive ``(conv, BatchNorm2d)`` entries of an ``nn.Sequential``, and the
    ``convN``/``bnN`` pairs of torchvision's residual blocks and stem. The model must be in eval mode; the result
    is inference-only (training would need the BatchNorms). Returns the number of folded BatchNorms.
    """
    if model.training:
        raise RuntimeError("fold_batchnorm needs a model in eval mode (model.eval())")
    folded = 0
    for m in list(model.modules()):
        if isinstance(m, nn.Sequential):
            for i in range(len(m) - 1):
                if isinstance(m[i], _CONVS) and type(m[i + 1]) in (nn.BatchNorm2d,):
                    fold_conv_bn(m[i], m[i + 1])
                    m[i + 1] = nn.Identity()
                    folded += 1
        for conv_name, bn_name in _PAIRS:
            conv, bn = getattr(m, conv_name, None), getattr(m, bn_name, None)
            if isinstance(conv, _CONVS) and isinstance(bn, nn.BatchNorm2d):
                fold_conv_bn(conv, bn)
                setattr(m, bn_name, nn.Identity())
                folded += 1
    return folded
