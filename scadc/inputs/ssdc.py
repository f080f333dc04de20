"""SSDC (Ma, Cavalheiro & Karaman, "Self-supervised Sparse-to-Dense", ICRA 2019): the lidar completion network
SCADC's paper uses.

A re-implementation of the official ``DepthCompletionNet`` (fangchangma/self-supervised-depth-completion @
48a73af3, ``model.py``) that loads the released ``model_best.pth.tar`` files as distributed::

    from scadc.inputs.ssdc import load_official_checkpoint
    net = load_official_checkpoint("model_best.pth.tar")       # eval mode; rgbd or gd, told by the first layer
    depth = net(rgb, sparse)                                    # [B,1,H,W] metres

Tensor contract: ``rgb [B,3,H,W]`` float **0..255, not normalised** (the float of the uint8 PNG), ``sparse
[B,1,H,W]`` lidar depth in metres, 0 = no return; any ``H x W``. The output is depth in metres ``[B,1,H,W]``,
``relu(100 y - 0.9) + 0.9`` of the last 1x1 convolution ``y`` (the official eval-mode output: a 0.9 m floor).

Input modes, as the releases use them (:data:`MODES`):

* ``rgbd`` (the supervised model): ``conv1_d`` 1->16 on depth, ``conv1_img`` 3->48 on RGB;
* ``gd`` (the self-supervised model): ``conv1_d`` 1->32, ``conv1_img`` 1->32 on the grey image, which the official
  loader makes with PIL's ``convert('L')``; :func:`grey` computes the same integers from ``rgb`` (for RGB holding
  integer values, as from a PNG).

Module and parameter names are the official ones. The encoder is torchvision's ResNet-34 (or -18) ``layer1..4``
without its stem, at full resolution on the 64-channel first layer; the model's own layers use LeakyReLU(0.2).

Deliberate choice beyond the official code: the official network needs H and W to be multiples of 16 (its
loader crops 1216x352); other sizes are padded with zeros (black image, no lidar) on the top and right up to the
next multiple of 16 and cropped off the output, as PSMNet's ``submission.py`` pads (always, while torch.export
traces it, so that the exported graph keeps H and W dynamic).
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F  # noqa: N812 (the PyTorch convention)
from torch import nn
from torchvision.models import resnet

from scadc.inputs.checkpoints import CheckpointError, load_checked, read_checkpoint, tensor_dict
from scadc.inputs.fusion import InferenceForm
from scadc.inputs.fusion import optimize_for_inference as _optimize

MODES = ("rgbd", "gd")
LAYERS = {18: (2, 2, 2, 2), 34: (3, 4, 6, 3)}  # ResNets with 512 channels: the official decoder's sizes need them
MIN_DEPTH = 0.9  # metres: "the minimum range of Velodyne is around 3 feet"
MULTIPLE = 16


def grey(rgb: torch.Tensor) -> torch.Tensor:
    """``[B,3,H,W]`` RGB 0..255 -> ``[B,1,H,W]`` grey 0..255 as PIL's ``convert('L')``:
    ``(19595 R + 38470 G + 7471 B + 32768) >> 16`` (ITU-R 601-2 luma in 16-bit fixed point)."""
    w = torch.tensor([19595, 38470, 7471], dtype=torch.float64, device=rgb.device).view(1, 3, 1, 1)
    luma = (rgb.double().round() * w).sum(1, keepdim=True) + 32768
    return torch.floor(luma / 65536).to(rgb.dtype if rgb.is_floating_point() else torch.float32)


class ConvBNReLU(nn.Sequential):
    """``conv_bn_relu``: Conv2d (bias only without BN) [+ BatchNorm2d] [+ LeakyReLU(0.2)]."""

    def __init__(self, cin: int, cout: int, kernel: int, stride: int = 1, padding: int = 0, bn: bool = True,
                 relu: bool = True) -> None:
        layers: list[nn.Module] = [nn.Conv2d(cin, cout, kernel, stride, padding, bias=not bn)]
        layers += [nn.BatchNorm2d(cout)] if bn else []
        layers += [nn.LeakyReLU(0.2, inplace=True)] if relu else []
        super().__init__(*layers)


class ConvTBNReLU(nn.Sequential):
    """``convt_bn_relu``: ConvTranspose2d without bias + BatchNorm2d + LeakyReLU(0.2)."""

    def __init__(self, cin: int, cout: int, stride: int, output_padding: int) -> None:
        super().__init__(nn.ConvTranspose2d(cin, cout, 3, stride, 1, output_padding, bias=False),
                         nn.BatchNorm2d(cout), nn.LeakyReLU(0.2, inplace=True))


def resnet_layers(layers: int) -> list[nn.Sequential]:
    """torchvision ResNet-``layers``'s ``layer1..4`` (random weights; the checkpoint replaces them)."""
    if layers not in LAYERS:
        raise ValueError(f"SSDC: layers must be one of {', '.join(map(str, LAYERS))}, got {layers}")
    net = getattr(resnet, f"resnet{layers}")(weights=None)
    return [net.layer1, net.layer2, net.layer3, net.layer4]


class DepthCompletionNet(InferenceForm):
    """The official network: first layers per input, ResNet encoder, transposed-conv decoder with skips.

    Args:
        mode: ``rgbd`` or ``gd`` (see the module doc).
        layers: 34 (the releases) or 18.
    """

    def __init__(self, mode: str = "rgbd", layers: int = 34) -> None:
        super().__init__()
        if mode not in MODES:
            raise ValueError(f"SSDC: mode must be one of {', '.join(MODES)}, got {mode!r}")
        self.mode, self.layers = mode, layers
        d_channels = 64 // len(mode)  # 16 for rgbd, 32 for gd
        self.conv1_d = ConvBNReLU(1, d_channels, 3, 1, 1)
        self.conv1_img = ConvBNReLU(3 if mode == "rgbd" else 1, 64 - d_channels, 3, 1, 1)
        self.conv2, self.conv3, self.conv4, self.conv5 = resnet_layers(layers)
        self.conv6 = ConvBNReLU(512, 512, 3, 2, 1)
        self.convt5 = ConvTBNReLU(512, 256, 2, 1)
        self.convt4 = ConvTBNReLU(768, 128, 2, 1)
        self.convt3 = ConvTBNReLU(256 + 128, 64, 2, 1)
        self.convt2 = ConvTBNReLU(128 + 64, 64, 2, 1)
        self.convt1 = ConvTBNReLU(128, 64, 1, 0)
        self.convtf = ConvBNReLU(128, 1, 1, 1, 0, bn=False, relu=False)

    def forward(self, rgb: torch.Tensor, sparse: torch.Tensor) -> torch.Tensor:
        """``rgb [B,3,H,W]`` 0..255 and ``sparse [B,1,H,W]`` metres -> depth ``[B,1,H,W]`` metres (>= 0.9)."""
        if rgb.dim() != 4 or rgb.shape[1] != 3 or sparse.shape != (rgb.shape[0], 1, *rgb.shape[2:]):
            raise ValueError(f"SSDC: rgb {tuple(rgb.shape)} must be [B,3,H,W] and sparse {tuple(sparse.shape)} "
                             f"[B,1,H,W] of the same size")
        H, W = rgb.shape[-2:]
        top, right = ((-n) % MULTIPLE for n in (H, W))
        # traced (symbolic sizes) always padded, without a branch on the amounts, so that torch.export keeps H and
        # W dynamic; eager, an aligned input is not copied
        if not (isinstance(top, int) and isinstance(right, int)) or top or right:
            rgb, sparse = (F.pad(x, (0, right, top, 0)) for x in (rgb, sparse))
        image = rgb if self.mode == "rgbd" else grey(rgb)
        conv1 = torch.cat((self.conv1_d(sparse), self.conv1_img(image)), 1)  # depth first
        conv2 = self.conv2(conv1)
        conv3 = self.conv3(conv2)  # 1/2
        conv4 = self.conv4(conv3)  # 1/4
        conv5 = self.conv5(conv4)  # 1/8
        y = self.conv6(conv5)  # 1/16
        for layer, skip in ((self.convt5, conv5), (self.convt4, conv4), (self.convt3, conv3), (self.convt2, conv2),
                            (self.convt1, conv1)):
            y = torch.cat((layer(y), skip), 1)  # decoder output first
        y = self.convtf(y)
        depth = F.relu(100 * y - MIN_DEPTH) + MIN_DEPTH
        return depth[..., top:, : depth.shape[-1] - right]


# ---- the released checkpoints ---------------------------------------------------------------------------------

def official_architecture(path: str | Path, state: dict[str, torch.Tensor]) -> tuple[str, int]:
    """``(mode, layers)`` of a released state_dict, from its first layer's shapes and its residual blocks.

    Raises:
        CheckpointError: a first layer or an encoder that no supported configuration has.
    """
    first = state.get("conv1_img.0.weight")
    if first is None or first.dim() != 4:
        raise CheckpointError(f"{path}: missing key 'conv1_img.0.weight' of the SSDC network (input modes "
                              f"{', '.join(MODES)} have it)")
    mode = {3: "rgbd", 1: "gd"}.get(int(first.shape[1]))
    if mode is None:
        raise CheckpointError(f"{path}: key 'conv1_img.0.weight' has {first.shape[1]} input channels; SSDC's rgbd "
                              f"has 3, gd 1")
    blocks = tuple(1 + max((int(k.split(".")[1]) for k in state if k.startswith(f"conv{i}.")), default=-1)
                   for i in (2, 3, 4, 5))
    layers = next((n for n, b in LAYERS.items() if b == blocks), None)
    if layers is None:
        raise CheckpointError(f"{path}: encoder blocks {blocks} (keys conv2..conv5) are no ResNet-18 or -34 "
                              f"(ResNet-34: {LAYERS[34]})")
    return mode, layers


def load_official_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> DepthCompletionNet:
    """A released SSDC checkpoint as distributed, loaded strictly, in eval mode.

    The file is what ``main.py`` writes through ``helper.save_checkpoint``: ``{'epoch', 'model', 'best_result',
    'optimizer', 'args'}`` with ``'model'`` from ``model.module.state_dict()`` (no ``module.`` prefix). It is read
    with ``weights_only=True``, allowing ``argparse.Namespace`` and loading ``metrics.Result`` as an empty stand-in
    (its module need not be importable). Half-precision tensors are cast to float32.

    Raises:
        CheckpointError: a file that is not a PyTorch checkpoint, or not this layout, or a missing, unexpected or
            mis-shaped key (one line naming the file and the key).
    """
    obj = read_checkpoint(path, map_location=map_location)
    state = dict(tensor_dict(path, obj, "model", "SSDC's main.py"))
    mode, layers = official_architecture(path, state)
    return load_checked(path, state, DepthCompletionNet(mode, layers), f"SSDC {mode} ResNet-{layers} network")


def optimize_for_inference(model: DepthCompletionNet, channels_last: bool = True) -> DepthCompletionNet:
    """A new module with every BatchNorm folded into its convolution, eval mode, no gradients, inference-only (its
    ``train()`` raises), by default with ``channels_last`` weights; ``model`` is left untouched."""
    return _optimize(model, channels_last=channels_last)
