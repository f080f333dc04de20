"""The ``scadc`` entry of the ONNX export (``depthseg export scadc --checkpoint C --out scadc.onnx``).

:func:`scadc_onnx_parts` gives what an exporter needs from a ``depthseg train-depth`` checkpoint: the network in
its inference form (BatchNorm folded, heads collapsed; contiguous memory format) wrapped to return two tensors
``depth [B,1,H,W]`` (metres) and ``confidence [B,1,H,W]`` (M_lidar), example inputs, input names and dynamic
axes (batch, height, width; any H and W, padded to multiples of 4 inside and cropped back).
:func:`scadc_spec` is the same as the :class:`depthseg.export.ExportSpec` of the export registry
(``EXPORTS["scadc"] = scadc_spec``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

from depthseg.errors import DepthsegError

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


def _network(checkpoint: Mapping[str, Any]) -> nn.Module:
    from depthseg.completion.task import model_from_config
    from scadc.inference import optimize_for_inference

    config, state = checkpoint.get("config"), checkpoint.get("model")
    if not isinstance(config, Mapping) or "model" not in config or not isinstance(state, Mapping):
        raise DepthsegError("not a depthseg train-depth checkpoint (needs 'config' with a 'model' section and "
                            "'model' weights)")
    try:
        net = model_from_config(config)
        net.load_state_dict(state, strict=True)
    except (ValueError, RuntimeError) as e:
        raise DepthsegError(f"the checkpoint's weights do not fit its SCADC config ({str(e).splitlines()[0]})") \
            from None
    return optimize_for_inference(net.eval(), channels_last=False)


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
    module = DepthAndConfidence(_network(checkpoint)).eval()
    axes = {name: {0: "batch", 2: "height", 3: "width"} for name in (*INPUT_NAMES, *OUTPUT_NAMES)}
    return module, example_inputs(), INPUT_NAMES, axes


def scadc_spec(checkpoint: Mapping[str, Any], build: Any = None):
    """The export registry's spec (:class:`depthseg.export.ExportSpec`) of a train-depth checkpoint; ``build`` is
    unused (the checkpoint's config builds the network)."""
    from depthseg.export import ExportSpec

    module, _, names, _ = scadc_onnx_parts(checkpoint)
    params = sum(p.numel() for p in module.parameters())
    return ExportSpec(module, (1, 1, 1), names, OUTPUT_NAMES,
                      f"SCADC, {params / 1e6:.2f} M parameters (inference form)")
