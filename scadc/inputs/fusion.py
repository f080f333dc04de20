"""The inference form of the input networks: every BatchNorm folded into the convolution before it.

``optimize_for_inference(model)`` means the same here as in the rest of the project (``scadc``, ``ssma``): it
**returns a new module** (eval mode, no gradients) computing the same outputs to float32 rounding, leaves ``model``
untouched, and the new module is inference-only: its ``train()`` raises (:class:`InferenceForm`, the networks'
base). The folding is torch's own :func:`torch.nn.utils.fusion.fuse_conv_bn_eval`.
"""

from __future__ import annotations

import copy

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

_CONVS = (nn.Conv2d, nn.Conv3d)
_TRANSPOSED = (nn.ConvTranspose2d, nn.ConvTranspose3d)
_BNS = (nn.BatchNorm2d, nn.BatchNorm3d)
_PAIRS = (("conv1", "bn1"), ("conv2", "bn2"), ("conv3", "bn3"))  # torchvision's residual blocks


class InferenceForm(nn.Module):
    """Base of the input networks: ``train()`` refuses the inference form :func:`optimize_for_inference` made (its
    BatchNorms are folded away, so it cannot train)."""

    inference_only = False

    def train(self, mode: bool = True) -> InferenceForm:
        if mode and self.inference_only:
            raise RuntimeError("this network is the inference form optimize_for_inference() made and cannot train")
        return super().train(mode)


def _fusable(conv: nn.Module, bn: nn.Module) -> bool:
    return isinstance(conv, _CONVS + _TRANSPOSED) and isinstance(bn, _BNS) and bn.track_running_stats


def _fuse(conv: nn.Module, bn: nn.Module) -> nn.Module:
    return fuse_conv_bn_eval(conv, bn, transpose=isinstance(conv, _TRANSPOSED))


def fold_batchnorm(model: nn.Module) -> int:
    """Fold, in place, each BatchNorm that directly follows a convolution: consecutive entries of an
    ``nn.Sequential``, and the ``convN``/``bnN`` attributes of torchvision's blocks. The BatchNorm becomes
    ``nn.Identity``. ``model`` must be in eval mode. Returns how many were folded."""
    if model.training:
        raise RuntimeError("fold_batchnorm needs a model in eval mode")
    folded = 0
    for m in list(model.modules()):
        if isinstance(m, nn.Sequential):
            for i in range(len(m) - 1):
                if _fusable(m[i], m[i + 1]):
                    m[i], m[i + 1] = _fuse(m[i], m[i + 1]), nn.Identity()
                    folded += 1
        for conv_name, bn_name in _PAIRS:
            conv, bn = getattr(m, conv_name, None), getattr(m, bn_name, None)
            if conv is not None and bn is not None and _fusable(conv, bn):
                setattr(m, conv_name, _fuse(conv, bn))
                setattr(m, bn_name, nn.Identity())
                folded += 1
    return folded


@torch.no_grad()
def optimize_for_inference(model: nn.Module, channels_last: bool = False) -> nn.Module:
    """A new module: a copy of ``model`` in eval mode with its BatchNorms folded, no gradients, inference-only (an
    :class:`InferenceForm`'s ``train()`` raises); optionally with ``torch.channels_last`` weights (2-D networks).
    ``model`` itself is left as it is."""
    fast = copy.deepcopy(model).eval()
    fold_batchnorm(fast)
    if channels_last:
        fast = fast.to(memory_format=torch.channels_last)
    for p in fast.parameters():
        p.requires_grad_(False)
    fast.inference_only = True
    return fast
