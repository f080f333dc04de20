"""The fast inference form of AdapNet++ and SSMA: same outputs (to float32 rounding), fewer operations.

:func:`optimize_for_inference` returns a new module and leaves its input untouched (as
:func:`scadc.inference.optimize_for_inference` does): in eval mode, every BatchNorm that follows a convolution
folded into it (torch's :func:`torch.nn.utils.fusion.fuse_conv_bn_weights`, also for the transposed and the
multiscale convolutions), optionally in channels-last memory format, and inference-only (``train()`` raises).
"""

from __future__ import annotations

import copy
from typing import TypeVar

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_weights

from ssma.backbone import MultiscaleConv2d

_CONVS = (nn.Conv2d, nn.ConvTranspose2d, MultiscaleConv2d)
_PAIRS = (("conv1", "bn1"), ("conv2", "bn2"), ("conv3", "bn3"))

M = TypeVar("M", bound=nn.Module)


@torch.no_grad()
def fold_conv_bn(conv: nn.Module, bn: nn.BatchNorm2d) -> nn.Module:
    """``conv`` with ``bn`` (its running statistics) folded into its weight and bias, in place:
    ``bn(conv(x)) == conv(x)`` afterwards. A transposed conv keeps its output channels in dim 1."""
    if isinstance(conv, nn.ConvTranspose2d) and conv.groups != 1:
        raise ValueError("folding into a grouped transposed conv is not supported")
    conv.weight, conv.bias = fuse_conv_bn_weights(conv.weight, conv.bias, bn.running_mean, bn.running_var, bn.eps,
                                                  bn.weight, bn.bias, transpose=isinstance(conv, nn.ConvTranspose2d))
    return conv


def fold_batchnorm(model: nn.Module) -> int:
    """Fold every BatchNorm that directly follows a convolution into it and replace it by ``nn.Identity``, in place.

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


@torch.no_grad()
def optimize_for_inference(model: M, channels_last: bool = True) -> M:
    """A copy of ``model`` (an :class:`~ssma.AdapNetPP` or :class:`~ssma.SSMA`) for fast inference; ``model`` is
    left untouched.

    The copy is in eval mode, its BatchNorms folded (:func:`fold_batchnorm`), its parameters without gradients and,
    with ``channels_last``, its weights and forward in channels-last memory format (faster convolutions on CPU;
    SSMA at 384x768, 2 threads: 1.44x faster than as built in ``bench/bench_ssma.py``). It is inference-only:
    its ``train()`` raises.
    """
    fast = copy.deepcopy(model).eval()
    fold_batchnorm(fast)
    if channels_last:
        fast = fast.to(memory_format=torch.channels_last)
    for p in fast.parameters():
        p.requires_grad_(False)
    fast._channels_last = channels_last
    fast._inference_only = True
    return fast
