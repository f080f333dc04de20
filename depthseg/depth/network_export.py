"""The input networks' ONNX export specs (``depthseg export psmnet|ssdc``), from the released checkpoint files.

Each spec loads the file with its depth source's loader (:meth:`~depthseg.depth.network_source.NetworkSource.load`:
the same checks and one-line errors as ``depthseg depth --source psmnet:...|ssdc:...``) and exports the network in
the inference form the source runs (BatchNorm folded), with the inputs of its forward:

* ``psmnet``: ``left``, ``right`` ``[B,3,H,W]`` normalised as the official code (``scadc.inputs.psmnet.normalize``:
  /255, ImageNet mean and std) -> ``disparity [B,1,H,W]`` pixels of the left image; maxdisp 192 and align_corners
  True, the released KITTI models' (:func:`psmnet_spec` takes others).
* ``ssdc``: ``rgb [B,3,H,W]`` 0..255 (not normalised) and ``sparse [B,1,H,W]`` lidar metres (0 = no return) ->
  ``depth [B,1,H,W]`` metres; the ``gd`` release takes the same (it makes the grey image inside).

Batch, H and W are dynamic in both graphs, padding included (PSMNet: to a multiple of 16 and at least 256; SSDC:
to a multiple of 16). PSMNet is traced with torch's size-oblivious shapes (its 64x64 SPP pool gives 1 row at some
sizes and more at others). Only the functions import torch, so that the command line lists the models without it.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from depthseg.export import ExportSpec, describe

if TYPE_CHECKING:
    import torch

PSMNET_INPUTS, PSMNET_OUTPUTS = ("left", "right"), ("disparity",)
SSDC_INPUTS, SSDC_OUTPUTS = ("rgb", "sparse"), ("depth",)


def psmnet_example(batch: int, height: int, width: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """A random image pair as the network sees it: the right view the left one shifted by 8 px, both normalised."""
    import torch

    from scadc.inputs.psmnet import normalize

    left = torch.rand(batch, 3, height, width + 8, generator=g) * 255
    return normalize(left[..., 8:]), normalize(left[..., :width])


def ssdc_example(batch: int, height: int, width: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """An integer RGB image 0..255 (as from a PNG) and lidar on about 5 % of the pixels, 2..80 m."""
    import torch

    rgb = torch.randint(0, 256, (batch, 3, height, width), generator=g).float()
    hit = torch.rand(batch, 1, height, width, generator=g) < 0.05
    return rgb, torch.where(hit, 2 + 78 * torch.rand(batch, 1, height, width, generator=g), torch.zeros(()))


def psmnet_spec(checkpoint: Path, maxdisp: int = 192, align_corners: bool = True) -> ExportSpec:
    """``depthseg export psmnet``: a released PSMNet checkpoint (``pretrained_model_KITTI2015.tar``; stacked
    hourglass or basic, told by its keys).

    Raises:
        DepthsegError: the psmnet source's: a missing file, a file that is no PSMNet release (naming the key).
    """
    from depthseg.depth.psmnet_source import PSMNetParams, PSMNetSource

    source = PSMNetSource(PSMNetParams(checkpoint=str(checkpoint), device="cpu", maxdisp=maxdisp,
                                       align_corners=align_corners))
    net = source.load()
    what = f"PSMNet {source.variant} (inference form), maxdisp {maxdisp}, align_corners {align_corners}"
    return ExportSpec(net, (3, 3), PSMNET_INPUTS, PSMNET_OUTPUTS, describe(what, net), example=psmnet_example,
                      size_oblivious=True)


def ssdc_spec(checkpoint: Path) -> ExportSpec:
    """``depthseg export ssdc``: a released SSDC ``model_best.pth.tar`` (``rgbd`` or ``gd``, told by its first
    layer).

    Raises:
        DepthsegError: the ssdc source's: a missing file, a file that is no SSDC release (naming the key).
    """
    from depthseg.depth.network_source import NetworkParams
    from depthseg.depth.ssdc_source import SSDCSource

    source = SSDCSource(NetworkParams(checkpoint=str(checkpoint), device="cpu"))
    net = source.load()
    what = f"SSDC {source.mode} ResNet-{source.layers} (inference form)"
    return ExportSpec(net, (3, 1), SSDC_INPUTS, SSDC_OUTPUTS, describe(what, net), example=ssdc_example)
