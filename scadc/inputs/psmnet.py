"""PSMNet (Chang & Chen, "Pyramid Stereo Matching Network", CVPR 2018): the stereo network SCADC's paper uses.

A re-implementation of the official code (JiaRenChang/PSMNet @ 87ac9093, ``models/stackhourglass.py``,
``models/basic.py``, ``models/submodule.py``, pre-processing of ``submission.py``) that loads the released
checkpoints (``pretrained_model_KITTI2015.tar``, ``..._KITTI2012.tar``, the SceneFlow models) as distributed::

    from scadc.inputs.psmnet import load_official_checkpoint, normalize
    net = load_official_checkpoint("pretrained_model_KITTI2015.tar")        # eval mode, stackhourglass(192)
    disp = net(normalize(left_uint8), normalize(right_uint8))               # [B,1,H,W] pixels, left reference

Tensor contract: ``left``, ``right`` ``[B,3,H,W]`` float, RGB normalised as the official code (values / 255, then
ImageNet mean and std: :func:`normalize`); any ``H x W``. The output is the disparity of the left image in pixels,
``[B,1,H,W]``, in ``[0, maxdisp - 1]``.

Module and parameter names are the official ones (a released key less its ``module.`` prefix is a key here).
Things of the official code a re-implementation must keep (read from it; the paper differs in places):

* ``softmax(+cost)`` over disparities, not ``softmax(-cost)``; the cost volume's both halves are 0 for ``x < d``;
* ``dres4`` gets ``pre1`` again (not ``pre2``); each hourglass output adds ``cost0``; eval returns the third
  prediction, from the cumulative ``cost1 + cost2 + cost3``;
* ``BasicBlock`` has no ReLU after the residual sum; ``convbn``'s padding is the dilation when dilation > 1;
* the feature concatenation order ``[layer2, layer4, branch4, branch3, branch2, branch1]``.

Deliberate choices beyond the official code:

* **Padding.** As ``submission.py``: zeros (in normalised space) on the **top** and **right** up to a multiple of
  16, cropped off the output. The official network also needs each padded side >= 256 (its SPP's 64x64 average
  pool runs on the 1/4-resolution features; smaller inputs fail there); smaller inputs are padded the same way up
  to 256, which the official code cannot run at all.
* **align_corners.** The official code calls ``F.upsample`` without ``align_corners``; PyTorch <= 0.3.1 (which
  the KITTI models were trained with) behaved as ``True``, and the maintainer says to use ``True`` from 0.4.0 on
  (issue #61), except for the 2021 SceneFlow model trained with torch 1.8.1 (``False``, issue #224). Default
  ``True``; the two differ by about 10 px on average.
* ``forward`` is the official eval-mode forward in both modes (the training-mode three-output form is not built).
* **Export.** ``forward`` traces with dynamic batch, H and W (``torch.export``, ONNX): the padding is computed with
  ``torch.sym_max`` and applied without a branch on its amounts, the two views' features are split by the batch
  size, the cost volume is built by stacking padded slices (:func:`cost_volume`), and the final upsampling is
  :func:`resize_linear` while exporting (eager, ``F.interpolate`` as the official code).
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F  # noqa: N812 (the PyTorch convention)
from torch import nn

from scadc.inputs.checkpoints import CheckpointError, load_checked, read_checkpoint, tensor_dict
from scadc.inputs.fusion import InferenceForm
from scadc.inputs.fusion import optimize_for_inference as _optimize

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
MULTIPLE = 16  # submission.py pads H and W to a multiple of 16
MIN_SIDE = 256  # the SPP's 64x64 pool on 1/4-resolution features
VARIANTS = ("stackhourglass", "basic")


# ---- pre-processing -------------------------------------------------------------------------------------------

def normalize(rgb: torch.Tensor) -> torch.Tensor:
    """``[B,3,H,W]`` RGB, uint8 or float 0..255 -> the official input: ``/255``, then ImageNet mean and std
    (``transforms.ToTensor()`` + ``transforms.Normalize`` of ``submission.py``)."""
    x = rgb.float().div(255)
    mean = torch.tensor(IMAGENET_MEAN, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    return (x - mean) / std


def padding(height: int, width: int) -> tuple[int, int]:
    """``(top_pad, right_pad)``: to the next multiple of 16 as ``submission.py``, and to at least 256.

    Written as ``16 * ceil(max(n, 256) / 16) - n`` (the same number, 256 being a multiple of 16) with
    ``torch.sym_max``, so that torch.export keeps a symbolic size symbolic (ONNX export with dynamic H and W)."""
    def pad(n: int) -> int:
        return MULTIPLE * ((torch.sym_max(n, MIN_SIDE) + MULTIPLE - 1) // MULTIPLE) - n
    return pad(height), pad(width)


# ---- blocks (official names) ----------------------------------------------------------------------------------

class ConvBN(nn.Sequential):
    """``convbn``: Conv2d without bias + BatchNorm2d; padding = dilation when dilation > 1, else ``pad``."""

    def __init__(self, cin: int, cout: int, kernel: int, stride: int, pad: int, dilation: int) -> None:
        super().__init__(nn.Conv2d(cin, cout, kernel, stride, dilation if dilation > 1 else pad, dilation,
                                   bias=False), nn.BatchNorm2d(cout))


class ConvBN3d(nn.Sequential):
    """``convbn_3d``: Conv3d without bias + BatchNorm3d."""

    def __init__(self, cin: int, cout: int, kernel: int, stride: int, pad: int) -> None:
        super().__init__(nn.Conv3d(cin, cout, kernel, stride, pad, bias=False), nn.BatchNorm3d(cout))


class DeconvBN3d(nn.Sequential):
    """ConvTranspose3d (k3, s2, p1, output_padding 1, no bias) + BatchNorm3d: doubles D, H and W."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__(nn.ConvTranspose3d(cin, cout, 3, stride=2, padding=1, output_padding=1, bias=False),
                         nn.BatchNorm3d(cout))


class BasicBlock(nn.Module):
    """Residual block of the feature extractor: ``conv2(relu(conv1(x))) + shortcut(x)``, no ReLU after the sum."""

    def __init__(self, cin: int, cout: int, stride: int, downsample: nn.Module | None, pad: int,
                 dilation: int) -> None:
        super().__init__()
        self.conv1 = nn.Sequential(ConvBN(cin, cout, 3, stride, pad, dilation), nn.ReLU(inplace=True))
        self.conv2 = ConvBN(cout, cout, 3, 1, pad, dilation)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shortcut = x if self.downsample is None else self.downsample(x)
        return self.conv2(self.conv1(x)) + shortcut


class SPPBranch(nn.Sequential):
    """``AvgPool2d(s, stride=s)`` (floor, the remainder dropped) + 1x1 convbn 128->32 + ReLU."""

    def __init__(self, size: int) -> None:
        super().__init__(nn.AvgPool2d((size, size), stride=(size, size)), ConvBN(128, 32, 1, 1, 0, 1),
                         nn.ReLU(inplace=True))


def _layer(cin: int, cout: int, blocks: int, stride: int, pad: int, dilation: int) -> nn.Sequential:
    downsample = None
    if stride != 1 or cin != cout:
        downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))
    return nn.Sequential(BasicBlock(cin, cout, stride, downsample, pad, dilation),
                         *(BasicBlock(cout, cout, 1, None, pad, dilation) for _ in range(1, blocks)))


class FeatureExtraction(nn.Module):
    """Shared 2-D feature extractor with spatial pyramid pooling: ``[B,3,H,W]`` -> ``[B,32,H/4,W/4]``."""

    out_channels = 32
    stride = 4

    def __init__(self, align_corners: bool = True) -> None:
        super().__init__()
        self.align_corners = align_corners
        self.firstconv = nn.Sequential(ConvBN(3, 32, 3, 2, 1, 1), nn.ReLU(inplace=True),
                                       ConvBN(32, 32, 3, 1, 1, 1), nn.ReLU(inplace=True),
                                       ConvBN(32, 32, 3, 1, 1, 1), nn.ReLU(inplace=True))
        self.layer1 = _layer(32, 32, 3, 1, 1, 1)
        self.layer2 = _layer(32, 64, 16, 2, 1, 1)
        self.layer3 = _layer(64, 128, 3, 1, 1, 1)
        self.layer4 = _layer(128, 128, 3, 1, 1, 2)
        self.branch1, self.branch2, self.branch3, self.branch4 = (SPPBranch(s) for s in (64, 32, 16, 8))
        self.lastconv = nn.Sequential(ConvBN(320, 128, 3, 1, 1, 1), nn.ReLU(inplace=True),
                                      nn.Conv2d(128, 32, 1, bias=False))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        raw = self.layer2(self.layer1(self.firstconv(x)))
        skip = self.layer4(self.layer3(raw))
        size = skip.shape[-2:]
        pyramid = [F.interpolate(branch(skip), size=size, mode="bilinear", align_corners=self.align_corners)
                   for branch in (self.branch4, self.branch3, self.branch2, self.branch1)]
        return self.lastconv(torch.cat((raw, skip, *pyramid), 1))


class Hourglass(nn.Module):
    """3-D encoder-decoder of the stacked-hourglass network: ``(x, presqu, postsqu) -> (out, pre, post)``."""

    def __init__(self, c: int) -> None:
        super().__init__()
        self.conv1 = nn.Sequential(ConvBN3d(c, 2 * c, 3, 2, 1), nn.ReLU(inplace=True))
        self.conv2 = ConvBN3d(2 * c, 2 * c, 3, 1, 1)
        self.conv3 = nn.Sequential(ConvBN3d(2 * c, 2 * c, 3, 2, 1), nn.ReLU(inplace=True))
        self.conv4 = nn.Sequential(ConvBN3d(2 * c, 2 * c, 3, 1, 1), nn.ReLU(inplace=True))
        self.conv5 = DeconvBN3d(2 * c, 2 * c)
        self.conv6 = DeconvBN3d(2 * c, c)

    def forward(self, x: torch.Tensor, presqu: torch.Tensor | None,
                postsqu: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        pre = self.conv2(self.conv1(x))  # 1/8
        pre = F.relu(pre if postsqu is None else pre + postsqu)
        out = self.conv4(self.conv3(pre))  # 1/16
        post = F.relu(self.conv5(out) + (pre if presqu is None else presqu))  # 1/8
        return self.conv6(post), pre, post  # 1/4, no ReLU


def _classifier() -> nn.Sequential:
    return nn.Sequential(ConvBN3d(32, 32, 3, 1, 1), nn.ReLU(inplace=True), nn.Conv3d(32, 1, 3, 1, 1, bias=False))


def _residual3d() -> nn.Sequential:
    return nn.Sequential(ConvBN3d(32, 32, 3, 1, 1), nn.ReLU(inplace=True), ConvBN3d(32, 32, 3, 1, 1))


def cost_volume(left: torch.Tensor, right: torch.Tensor, disparities: int) -> torch.Tensor:
    """Concatenation volume ``[B, 2C, D, h, w]``: left features, then right features shifted by ``d``; both are 0
    where ``x < d``, as the official code builds it.

    The official code writes each slice into a zero volume; here each slice is padded and the slices stacked (the
    same numbers, about the same peak memory), which torch.export traces 5x faster and onnxruntime runs 2x faster
    than 2 x D in-place slice writes."""
    w = left.shape[-1]
    return torch.stack([torch.cat((F.pad(left[..., d:], (d, 0)), F.pad(right[..., : w - d], (d, 0))), 1)
                        for d in range(disparities)], 2)


def resize_linear(x: torch.Tensor, size: tuple[int, ...], align_corners: bool) -> torch.Tensor:
    """``F.interpolate(x, size, mode="linear" | "bilinear" | "trilinear", align_corners=...)`` written out: one
    dimension after the other (last first), each output the blend of its two source neighbours, with PyTorch's
    source coordinates (``dst * (n - 1) / (m - 1)``; without align_corners ``(dst + 0.5) * n / m - 0.5``, from 0).

    The same numbers to float32 rounding (2e-7 of the largest value); used where torch.export traces the network,
    because onnxruntime's ``Resize`` computes the source coordinates otherwise, which at the full KITTI frame put
    its PSMNet disparity 1.5e-4 of the largest disparity away (0.03 px), beyond the export's 1e-4 check."""
    for k, m in enumerate(reversed(size), 1):
        n = x.shape[-k]
        dst = torch.arange(m, dtype=x.dtype, device=x.device)
        if align_corners:
            src = dst * ((n - 1) / torch.sym_max(m - 1, 1))  # one output: the first source
        else:
            src = ((dst + 0.5) * (n / m) - 0.5).clamp(min=0)
        i0 = src.long().clamp(max=n - 1)
        weight = (src - i0).view(-1, *([1] * (k - 1)))
        a, b = x.index_select(-k, i0), x.index_select(-k, (i0 + 1).clamp(max=n - 1))
        x = a + (b - a) * weight
    return x


def regress_disparity(cost: torch.Tensor, maxdisp: int, size: tuple[int, int], align_corners: bool) -> torch.Tensor:
    """``[B,1,D/4,h,w]`` matching scores -> ``[B,1,H,W]`` disparity: trilinear upsampling to ``[maxdisp, H, W]``,
    softmax over disparities (of the scores as they are: ``softmax(+c)``) and its expectation. Exported (torch.export,
    ONNX), the upsampling is :func:`resize_linear`, which onnxruntime computes as PyTorch does."""
    if torch.compiler.is_exporting():
        cost = resize_linear(cost, (maxdisp, *size), align_corners).squeeze(1)
    else:
        cost = F.interpolate(cost, size=(maxdisp, *size), mode="trilinear", align_corners=align_corners).squeeze(1)
    prob = F.softmax(cost, dim=1)
    d = torch.arange(maxdisp, dtype=prob.dtype, device=prob.device).view(1, maxdisp, 1, 1)
    return torch.sum(prob * d, 1, keepdim=True)


class StereoNet(InferenceForm):
    """Padding (see the module doc), features of both views, the cost volume; subclasses give the 3-D part."""

    def __init__(self, maxdisp: int, align_corners: bool) -> None:
        super().__init__()
        if maxdisp < 4 or maxdisp % 4:
            raise ValueError(f"PSMNet: maxdisp must be a positive multiple of 4, got {maxdisp}")
        self.maxdisp = maxdisp
        self.align_corners = align_corners
        self.feature_extraction = FeatureExtraction(align_corners)

    def disparity(self, cost: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        raise NotImplementedError

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """``[B,3,H,W]`` normalised left and right images -> ``[B,1,H,W]`` disparity of the left one, pixels."""
        if left.shape != right.shape or left.dim() != 4 or left.shape[1] != 3:
            raise ValueError(f"PSMNet: left {tuple(left.shape)} and right {tuple(right.shape)} must both be "
                             f"[B,3,H,W]")
        B, _, H, W = left.shape
        top, right_pad = padding(H, W)
        # traced (symbolic sizes) always padded, without a branch on the amounts, so that torch.export keeps the
        # batch, H and W dynamic; eager, an aligned input is not copied
        if not (isinstance(top, int) and isinstance(right_pad, int)) or top or right_pad:
            left, right = (F.pad(x, (0, right_pad, top, 0)) for x in (left, right))
        features = self.feature_extraction(torch.cat((left, right), 0))  # one pass for both views
        ref, target = features[:B], features[B:]
        disp = self.disparity(cost_volume(ref, target, self.maxdisp // 4), left.shape[-2:])
        return disp[..., top:, : disp.shape[-1] - right_pad]


class PSMNet(StereoNet):
    """The stacked-hourglass network (``models/stackhourglass.py``), the released one."""

    variant = "stackhourglass"

    def __init__(self, maxdisp: int = 192, align_corners: bool = True) -> None:
        super().__init__(maxdisp, align_corners)
        self.dres0 = nn.Sequential(ConvBN3d(64, 32, 3, 1, 1), nn.ReLU(inplace=True), ConvBN3d(32, 32, 3, 1, 1),
                                   nn.ReLU(inplace=True))
        self.dres1 = _residual3d()
        self.dres2, self.dres3, self.dres4 = Hourglass(32), Hourglass(32), Hourglass(32)
        self.classif1, self.classif2, self.classif3 = _classifier(), _classifier(), _classifier()

    def disparity(self, cost: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        cost0 = self.dres0(cost)
        cost0 = self.dres1(cost0) + cost0
        out1, pre1, post1 = self.dres2(cost0, None, None)
        out1 = out1 + cost0
        out2, _, post2 = self.dres3(out1, pre1, post1)
        out2 = out2 + cost0
        out3, _, _ = self.dres4(out2, pre1, post2)  # pre1 again, as the official code
        out3 = out3 + cost0
        cost1 = self.classif1(out1)
        cost2 = self.classif2(out2) + cost1
        cost3 = self.classif3(out3) + cost2
        return regress_disparity(cost3, self.maxdisp, size, self.align_corners)


class PSMNetBasic(StereoNet):
    """The basic network (``models/basic.py``): five residual 3-D blocks, one classifier."""

    variant = "basic"

    def __init__(self, maxdisp: int = 192, align_corners: bool = True) -> None:
        super().__init__(maxdisp, align_corners)
        self.dres0 = nn.Sequential(ConvBN3d(64, 32, 3, 1, 1), nn.ReLU(inplace=True), ConvBN3d(32, 32, 3, 1, 1),
                                   nn.ReLU(inplace=True))
        self.dres1, self.dres2, self.dres3, self.dres4 = (_residual3d() for _ in range(4))
        self.classify = _classifier()

    def disparity(self, cost: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        cost0 = self.dres0(cost)
        for block in (self.dres1, self.dres2, self.dres3, self.dres4):
            cost0 = block(cost0) + cost0
        return regress_disparity(self.classify(cost0), self.maxdisp, size, self.align_corners)


def build_psmnet(variant: str = "stackhourglass", maxdisp: int = 192, align_corners: bool = True) -> StereoNet:
    """``stackhourglass`` (:class:`PSMNet`) or ``basic`` (:class:`PSMNetBasic`), randomly initialised."""
    if variant == "stackhourglass":
        return PSMNet(maxdisp, align_corners)
    if variant == "basic":
        return PSMNetBasic(maxdisp, align_corners)
    raise ValueError(f"PSMNet: variant must be one of {', '.join(VARIANTS)}, got {variant!r}")


# ---- the released checkpoints ---------------------------------------------------------------------------------

def convert_official_state_dict(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The released ``state_dict`` (saved from ``nn.DataParallel``: every key starts with ``module.``) in this
    module's keys: the prefix dropped, nothing else renamed."""
    return {k.removeprefix("module."): v for k, v in state.items()}


def official_variant(state: dict[str, torch.Tensor]) -> str:
    """Which network a converted state_dict is of: ``basic`` has a ``classify`` head, the hourglass net none."""
    return "basic" if any(k.startswith("classify.") for k in state) else "stackhourglass"


def load_official_checkpoint(path: str | Path, variant: str | None = None, maxdisp: int = 192,
                             align_corners: bool = True, map_location: str | torch.device = "cpu") -> StereoNet:
    """A released PSMNet checkpoint as distributed, loaded strictly, in eval mode.

    The file is what ``finetune.py`` / ``main.py`` write: ``{'epoch', 'state_dict', 'train_loss', ...}`` with the
    ``state_dict`` of ``nn.DataParallel(model)`` (the ``.tar`` name notwithstanding, a ``torch.save`` file), read
    with ``weights_only=True``.

    Args:
        path: the checkpoint file.
        variant: ``stackhourglass`` or ``basic``; None tells it from the keys.
        maxdisp: the disparity range (the released KITTI models: 192, ``submission.py``'s default). The
            weights do not depend on it.
        align_corners: see the module doc (True for the KITTI models).
        map_location: where the weights go.

    Raises:
        CheckpointError: a file that is not a PyTorch checkpoint, or not this layout, or a missing, unexpected or
            mis-shaped key (one line naming the file and the key).
    """
    obj = read_checkpoint(path, map_location=map_location)
    released = tensor_dict(path, obj, "state_dict", "PSMNet's finetune.py")
    state = convert_official_state_dict(released)
    names = {k.removeprefix("module."): k for k in released}
    variant = variant or official_variant(state)
    if variant not in VARIANTS:
        raise CheckpointError(f"{path}: PSMNet variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
    return load_checked(path, state, build_psmnet(variant, maxdisp, align_corners), f"PSMNet {variant} network",
                        file_key=lambda k: names.get(k, "module." + k))


def optimize_for_inference(model: StereoNet) -> StereoNet:
    """A new module with every BatchNorm folded into its convolution (2-D, 3-D and transposed 3-D), eval mode,
    no gradients, inference-only (its ``train()`` raises); ``model`` is left untouched."""
    return _optimize(model)
