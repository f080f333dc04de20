"""``ssdc``: SSDC lidar completion (:mod:`scadc.inputs.ssdc`) with its released weights.

Spec::

    ssdc:checkpoint=model_best.pth.tar
    ssdc:checkpoint=weights/model_best.pth.tar,batch=8

Options: the network sources' ``name``, ``device``, ``batch``, ``tf32`` (:mod:`depthseg.depth.network_source`).
The input mode (``rgbd``, the supervised release; ``gd``, the self-supervised one) is read from the checkpoint's
first layer.

The network sees image_2 as RGB 0..255 and the frame's velodyne_raw in metres (0 = no return), at the frame's
size (padded on the top and right to a multiple of 16 and cropped back; the official loader crops 1216x352
instead). Its output is dense, with the official 0.9 m floor. The output folder is ``ssdc`` unless ``name=``
is given (named from the options alone; the checkpoint is read when the maps are written).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from depthseg.depth.frame import Frame
from depthseg.depth.network_source import NetworkParams, NetworkSource


class SSDCSource(NetworkSource):
    """SSDC depth of the left camera from image_2 and velodyne_raw."""

    kind = "ssdc"

    def __init__(self, params: NetworkParams) -> None:
        super().__init__(params)
        self.mode: str | None = None  # rgbd or gd, and the encoder's depth: told by the checkpoint
        self.layers: int | None = None

    def load_network(self):
        from scadc.inputs.ssdc import load_official_checkpoint, optimize_for_inference

        net = load_official_checkpoint(self.checkpoint)
        self.mode, self.layers = net.mode, net.layers
        return optimize_for_inference(net)

    def settings(self) -> dict[str, Any]:
        return {"mode": self.mode, "layers": self.layers}

    @property
    def needs_lidar(self) -> bool:
        return True

    def forward(self, net, frames: Sequence[Frame], device: str) -> np.ndarray:
        import torch

        rgb = torch.from_numpy(np.stack([f.rgb_left for f in frames])).to(device).permute(0, 3, 1, 2).float()
        sparse = torch.from_numpy(np.stack([f.sparse_depth for f in frames])).to(device)[:, None].float()
        return net(rgb, sparse)[:, 0].float().cpu().numpy()
