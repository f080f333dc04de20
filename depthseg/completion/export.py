"""The ``scadc`` entry of the ONNX export (``depthseg export scadc --checkpoint C --out scadc.onnx``).

:func:`scadc_spec` is the :class:`depthseg.export.ExportSpec` of a ``depthseg train-depth`` checkpoint, over SCADC's
one checkpoint loader (:func:`depthseg.completion.task.load_trained`): the network in its inference form (BatchNorm
folded, heads collapsed; contiguous memory format) wrapped to return two tensors ``depth [B,1,H,W]`` (metres) and
``confidence [B,1,H,W]`` (M_lidar) from ``stereo``, ``lidar`` and ``sparse`` ``[B,1,H,W]`` metres (any H and W,
padded to multiples of 4 inside and cropped back). :func:`scadc_onnx_parts` gives the same module of a loaded
checkpoint dict with example inputs and dynamic axes.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from depthseg.export import ExportSpec, describe

INPUT_NAMES = ("stereo", "lidar", "sparse")
OUTPUT_NAMES = ("depth", "confidence")


class DepthAndConfidence(nn.Module):
    """``(stereo, lidar, sparse) -> (depth, confidence)`` of a SCADC network (tensors only, for export)."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, stereo: torch.Tensor, lidar: torch.Tensor, sparse: torch.Tensor):
        out = self.net(stereo, lidar, sparse)
        return out.depth, out.confidence


def inference_module(net: nn.Module) -> DepthAndConfidence:
    """The export module of a SCADC network: its inference form (a copy) returning ``(depth, confidence)``."""
    from scadc.inference import optimize_for_inference

    return DepthAndConfidence(optimize_for_inference(net, channels_last=False)).eval()


def example_inputs(batch: int = 1, height: int = 128, width: int = 416, seed: int = 0) -> tuple[torch.Tensor, ...]:
    """Plausible ``(stereo, lidar, sparse)`` metres; the sparse map holds about 5 % of lidar pixels."""
    g = torch.Generator().manual_seed(seed)
    stereo = 2 + 60 * torch.rand(batch, 1, height, width, generator=g)
    lidar = 2 + 60 * torch.rand(batch, 1, height, width, generator=g)
    sparse = torch.where(torch.rand(batch, 1, height, width, generator=g) < 0.05, lidar, torch.zeros(()))
    return stereo, lidar, sparse


def scadc_onnx_parts(checkpoint: Mapping[str, Any]):
    """``(module, example inputs, input names, dynamic axes)`` of a train-depth checkpoint (a loaded dict).

    Raises:
        DepthsegError: the dict is not a train-depth checkpoint or its weights do not fit its config.
    """
    from depthseg.completion.task import network_of_checkpoint

    module = inference_module(network_of_checkpoint(checkpoint))
    axes = {name: {0: "batch", 2: "height", 3: "width"} for name in (*INPUT_NAMES, *OUTPUT_NAMES)}
    return module, example_inputs(), INPUT_NAMES, axes


def scadc_spec(checkpoint: Path) -> ExportSpec:
    """The export spec of a train-depth checkpoint file (the ``scadc`` entry of ``depthseg export``).

    Raises:
        DepthsegError: not a train-depth checkpoint (naming the file).
    """
    from depthseg.completion.task import load_trained

    net, state = load_trained(checkpoint)
    module = inference_module(net)
    return ExportSpec(module, (1, 1, 1), INPUT_NAMES, OUTPUT_NAMES,
                      describe(f"SCADC (inference form), step {int(state.get('step', 0))}", module))
