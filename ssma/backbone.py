"""The AdapNet++ ResNet body: torchvision's residual blocks, output stride 16, multiscale residual units.

The body has torchvision's attribute names (``conv1, bn1, layer1..layer4``; blocks ``conv1, bn1, conv2, ...,
downsample``), so a torchvision ImageNet state dict (without ``fc``) loads into it with ``strict=True``; the
multiscale convolutions keep one ``weight`` of the original shape and split it by output channels.

Deviations from the official TensorFlow graph (DeepSceneSeg/AdapNet-pp), all for torchvision weight compatibility:

- post-activation torchvision blocks (ResNet v1.5: the stride sits in the 3x3 conv) instead of the pre-activation
  units of the original; the parameter count is the same up to BatchNorm vectors;
- no BatchNorm on the raw input: the network expects normalised inputs (ImageNet mean/std for RGB), as
  torchvision's weights do;
- the 70 % dropout acts on the output of block 4's last BatchNorm (after the last conv, before the residual
  addition), the closest place in a post-activation block to the original's "output of the last conv".
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
import torch.nn.functional as F  # noqa: N812 (the PyTorch convention)
from torch import nn
from torchvision.models import resnet as tv_resnet

from ssma.layers import scaled

#: the multiscale dilation rates of the released code (all 2: the released checkpoints were trained so) and of
#: the paper's figure (block 2 unit 4: 2; block 3 units 3-6: 2, 4, 8, 16). Each entry: (block, unit) -> rate,
#: units counted from 1 as in the paper.
MULTISCALE_RATES: dict[str, dict[tuple[int, int], int]] = {
    "released": {(2, 4): 2, (3, 3): 2, (3, 4): 2, (3, 5): 2, (3, 6): 2},
    "paper": {(2, 4): 2, (3, 3): 2, (3, 4): 4, (3, 5): 8, (3, 6): 16},
}

#: block type and units of each body.
BODIES: dict[str, tuple[type[nn.Module], tuple[int, int, int, int]]] = {
    "resnet18": (tv_resnet.BasicBlock, (2, 2, 2, 2)),
    "resnet34": (tv_resnet.BasicBlock, (3, 4, 6, 3)),
    "resnet50": (tv_resnet.Bottleneck, (3, 4, 6, 3)),
}

_WEIGHTS = {
    "resnet18": tv_resnet.ResNet18_Weights.DEFAULT,
    "resnet34": tv_resnet.ResNet34_Weights.DEFAULT,
    "resnet50": tv_resnet.ResNet50_Weights.DEFAULT,
}


class WeightsUnavailableError(RuntimeError):
    """ImageNet weights are neither in the torch hub cache nor downloadable (offline machine)."""


class MultiscaleConv2d(nn.Module):
    """A 3x3 convolution whose output channels are split in two halves: dilation 1 and dilation ``rate``.

    The two halves are concatenated (the AdapNet++ multiscale residual unit). One ``weight`` of shape
    ``[out, in, 3, 3]`` holds both halves (first ``out // 2`` filters: dilation 1), so the module is a drop-in
    replacement for the ``nn.Conv2d`` it replaces, ImageNet weights included.

    Two convolutions and a concatenation measured faster than one 5x5 convolution holding both halves with zero
    taps (40 vs 53 ms, 256 channels at 24x48, 2 threads, best of 15), the only way to make it one op.

    Args:
        in_channels, out_channels: channels; ``out_channels`` is split ``out // 2`` / ``out - out // 2``.
        rate: dilation of the second half. stride: stride of both halves.
    """

    def __init__(self, in_channels: int, out_channels: int, rate: int, stride: int = 1) -> None:
        super().__init__()
        self.in_channels, self.out_channels, self.rate, self.stride = in_channels, out_channels, rate, stride
        self.split = out_channels // 2
        self.weight = nn.Parameter(torch.empty(out_channels, in_channels, 3, 3))
        self.register_parameter("bias", None)  # set by BatchNorm folding (ssma.inference)
        nn.init.kaiming_normal_(self.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b1 = b2 = None
        if self.bias is not None:
            b1, b2 = self.bias[: self.split], self.bias[self.split :]
        y1 = F.conv2d(x, self.weight[: self.split], b1, self.stride, 1, 1)
        y2 = F.conv2d(x, self.weight[self.split :], b2, self.stride, self.rate, self.rate)
        return torch.cat((y1, y2), dim=1)

    def extra_repr(self) -> str:
        return (f"{self.in_channels}, {self.out_channels}, kernel_size=3, dilation=(1, {self.rate}), "
                f"stride={self.stride}")


class BatchNormDropout(nn.BatchNorm2d):
    """``BatchNorm2d`` followed by dropout (same state dict as the BatchNorm): the 70 % dropout of block 4."""

    def __init__(self, num_features: int, p: float) -> None:
        super().__init__(num_features)
        self.p = p

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.dropout(super().forward(x), self.p, self.training)

    def extra_repr(self) -> str:
        return super().extra_repr() + f", dropout={self.p}"


class ResNetBody(nn.Module):
    """A torchvision ResNet without pooling head, at output stride 16, with AdapNet++'s multiscale units.

    Tensor contract: ``forward(x [B, in_channels, H, W])`` (H, W multiples of 16) returns the outputs of the four
    blocks, ``[B, channels[i], H / strides[i], W / strides[i]]`` with ``strides = (4, 8, 16, 16)``.

    Args:
        block, layers: torchvision block class (``BasicBlock`` / ``Bottleneck``) and units per block.
        in_channels: input channels of the first conv.
        width: multiplier of every channel count (64, 128, 256, 512 base widths); 1.0 = torchvision's.
        multiscale_rates: ``(block, unit) -> rate`` (units from 1) of the units whose 3x3 conv is multiscale
            (``Bottleneck.conv2``; ``BasicBlock.conv2``, the stride-free second 3x3 conv).
        dropout: dropout probability after block 4's last BatchNorm (training only).
    """

    strides = (4, 8, 16, 16)

    def __init__(self, block: type[nn.Module], layers: Sequence[int], in_channels: int = 3, width: float = 1.0,
                 multiscale_rates: dict[tuple[int, int], int] | None = None, dropout: float = 0.7) -> None:
        super().__init__()
        planes = [scaled(p, width) for p in (64, 128, 256, 512)]
        self.inplanes = planes[0]
        self.conv1 = nn.Conv2d(in_channels, planes[0], kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(planes[0])
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        # output stride 16: block 4 keeps block 3's resolution and dilates every unit by 2
        self.layer1 = self._make_layer(block, planes[0], layers[0], stride=1, dilation=1)
        self.layer2 = self._make_layer(block, planes[1], layers[1], stride=2, dilation=1)
        self.layer3 = self._make_layer(block, planes[2], layers[2], stride=2, dilation=1)
        self.layer4 = self._make_layer(block, planes[3], layers[3], stride=1, dilation=2)
        self.channels = tuple(p * block.expansion for p in planes)
        del self.inplanes

        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        for (blk, unit), rate in (multiscale_rates or {}).items():
            units = getattr(self, f"layer{blk}")
            conv = units[unit - 1].conv2
            units[unit - 1].conv2 = MultiscaleConv2d(conv.in_channels, conv.out_channels, rate, conv.stride[0])
        last = self.layer4[-1]
        last_bn = last.bn3 if hasattr(last, "bn3") else last.bn2
        drop = BatchNormDropout(last_bn.num_features, dropout)
        if hasattr(last, "bn3"):
            last.bn3 = drop
        else:
            last.bn2 = drop

    def _make_layer(self, block: type[nn.Module], planes: int, units: int, stride: int,
                    dilation: int) -> nn.Sequential:
        downsample = None
        if stride != 1 or self.inplanes != planes * block.expansion:
            downsample = nn.Sequential(
                nn.Conv2d(self.inplanes, planes * block.expansion, 1, stride=stride, bias=False),
                nn.BatchNorm2d(planes * block.expansion))
        # torchvision's BasicBlock refuses dilation > 1: build it at dilation 1 and dilate its convs after
        kwargs = {"dilation": dilation} if block is tv_resnet.Bottleneck else {}
        blocks = [block(self.inplanes, planes, stride, downsample, **kwargs)]
        self.inplanes = planes * block.expansion
        blocks += [block(self.inplanes, planes, **kwargs) for _ in range(1, units)]
        if block is tv_resnet.BasicBlock and dilation > 1:
            for b in blocks:
                for conv in (b.conv1, b.conv2):
                    conv.dilation, conv.padding = (dilation, dilation), (dilation, dilation)
        return nn.Sequential(*blocks)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        c1 = self.layer1(x)
        c2 = self.layer2(c1)
        c3 = self.layer3(c2)
        c4 = self.layer4(c3)
        return c1, c2, c3, c4


def build_body(*, backbone: str = "resnet50", in_channels: int = 3, width: float = 1.0,
               rates: Literal["released", "paper"] = "released", dropout: float = 0.7,
               weights_backbone: Literal["imagenet"] | None = None) -> ResNetBody:
    """The AdapNet++ body for ``backbone`` (``resnet18``, ``resnet34``, ``resnet50``).

    Multiscale units sit in block 2's unit 4 and block 3's units 3-6 (``rates`` picks the released or the
    paper's dilation rates, :data:`MULTISCALE_RATES`). Bodies with fewer units (ResNet-18) keep the positions
    counted from the end of the block and never the first unit (ResNet-18: block 2 unit 2 and block 3 unit 2,
    with the rate of ResNet-50's block 3 unit 6).

    Args (keyword-only):
        backbone, in_channels, width, rates, dropout: see :class:`ResNetBody` and :data:`MULTISCALE_RATES`.
        weights_backbone: ``"imagenet"`` loads torchvision's default ImageNet weights (cached in
            ``torch.hub.get_dir()``; torchvision's name for the weights of a model's backbone); only with
            ``width=1.0``. For ``in_channels != 3`` see :func:`adapt_first_conv`.
    """
    if backbone not in BODIES:
        raise ValueError(f"unknown backbone {backbone!r}; choose one of {', '.join(BODIES)}")
    if rates not in MULTISCALE_RATES:
        raise ValueError(f"unknown multiscale rates {rates!r}; choose one of {', '.join(MULTISCALE_RATES)}")
    if weights_backbone not in (None, "imagenet"):
        raise ValueError(f"weights_backbone must be None or 'imagenet', not {weights_backbone!r}")
    if weights_backbone and width != 1.0:
        raise ValueError(f"ImageNet weights exist only for width 1.0, not {width}")
    block, layers = BODIES[backbone]
    body = ResNetBody(block, layers, in_channels, width, _place_rates(MULTISCALE_RATES[rates], layers), dropout)
    if weights_backbone == "imagenet":
        state = imagenet_state_dict(backbone)
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}
        if in_channels != 3:
            state["conv1.weight"] = adapt_first_conv(state["conv1.weight"], in_channels)
        body.load_state_dict(state, strict=True)
    return body


def _place_rates(rates: dict[tuple[int, int], int], layers: Sequence[int]) -> dict[tuple[int, int], int]:
    """Map the ResNet-50 unit positions of ``rates`` onto a body with ``layers`` units, counted from the end."""
    reference = (3, 4, 6, 3)
    placed = {}
    for (blk, unit), rate in rates.items():
        from_end = reference[blk - 1] - unit  # 0 = last unit
        target = layers[blk - 1] - from_end
        if target >= 2 or (target == 1 and layers[blk - 1] == 1):
            placed[(blk, target)] = rate
    return placed


def imagenet_state_dict(backbone: str) -> dict[str, torch.Tensor]:
    """torchvision's default ImageNet weights of ``backbone`` through its weights API (downloaded once into the
    torch hub cache). Offline and not cached: :class:`WeightsUnavailableError` naming the file and folder."""
    weights = _WEIGHTS[backbone]
    try:
        return weights.get_state_dict(progress=False, check_hash=True)
    except OSError as e:  # URLError, socket errors
        folder = f"{torch.hub.get_dir()}/checkpoints/"
        raise WeightsUnavailableError(
            f"ImageNet weights for {backbone} are not cached and cannot be downloaded ({e.__class__.__name__}): "
            f"download {weights.url} into {folder}") from None


def adapt_first_conv(weight: torch.Tensor, in_channels: int) -> torch.Tensor:
    """An RGB first-conv weight ``[out, 3, k, k]`` for ``in_channels`` inputs: the mean over the RGB filters,
    replicated for every input channel and scaled by ``3 / in_channels``, so that an input with the same value in
    every channel (a grey image) gives the same response as the RGB filters on that grey image."""
    mean = weight.mean(dim=1, keepdim=True)
    return mean.repeat(1, in_channels, 1, 1) * (3.0 / in_channels)


def count_parameters(module: nn.Module) -> int:
    """Number of parameters (trainable or not)."""
    return sum(p.numel() for p in module.parameters())


__all__ = ["BODIES", "MULTISCALE_RATES", "BatchNormDropout", "MultiscaleConv2d", "ResNetBody",
           "WeightsUnavailableError", "adapt_first_conv", "build_body", "count_parameters", "imagenet_state_dict"]
