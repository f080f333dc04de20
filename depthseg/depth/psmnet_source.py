"""``psmnet``: PSMNet stereo (:mod:`scadc.inputs.psmnet`) with its released weights, disparity turned into depth.

Spec::

    psmnet:checkpoint=pretrained_model_KITTI2015.tar
    psmnet:checkpoint=weights/pretrained_model_KITTI2015.tar,maxdisp=192,batch=2,device=cuda

Options: ``maxdisp=N`` (disparity range, default 192 as the released KITTI models; a multiple of 4),
``align_corners=0|1`` (default 1, the KITTI models'; 0 for the 2021 SceneFlow model), and the network sources'
``name``, ``device``, ``batch``, ``tf32`` (:mod:`depthseg.depth.network_source`). The variant (stacked hourglass
or basic) is read from the checkpoint's keys.

Each frame's images are normalised as ``submission.py`` does, padded on the top and right (a multiple of 16, at
least 256) and the disparity cropped back; depth is ``focal * baseline / disparity`` with the frame's own
calibration (as ``external:DIR,kind=disparity``). The output folder is ``psmnet``, with ``-maxdisp-N`` /
``-align_corners-false`` appended for non-default settings, unless ``name=`` is given: named from the options
alone, the checkpoint is read when the maps are written (:meth:`NetworkSource.bind`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from depthseg.depth.frame import Frame
from depthseg.depth.network_source import NetworkParams, NetworkSource
from depthseg.depth.source import option_suffix
from depthseg.errors import DepthsegError
from depthseg.geometry.disparity import disparity_to_depth


@dataclass(frozen=True)
class PSMNetParams(NetworkParams):
    """The options of ``psmnet`` (see the module doc)."""

    maxdisp: int = 192
    align_corners: bool = True


DEFAULTS = {"maxdisp": PSMNetParams.maxdisp, "align_corners": PSMNetParams.align_corners}


class PSMNetSource(NetworkSource):
    """PSMNet depth of the left camera from image_2 and image_3."""

    kind = "psmnet"
    params_type = PSMNetParams
    params: PSMNetParams

    def __init__(self, params: PSMNetParams) -> None:
        if params.maxdisp < 4 or params.maxdisp % 4:
            raise DepthsegError(f"psmnet: maxdisp must be a positive multiple of 4, got {params.maxdisp}")
        super().__init__(params)
        self.variant: str | None = None  # stackhourglass or basic, told by the checkpoint's keys

    @property
    def maxdisp(self) -> int:
        return self.params.maxdisp

    @property
    def align_corners(self) -> bool:
        return self.params.align_corners

    def load_network(self):
        from scadc.inputs.psmnet import load_official_checkpoint, optimize_for_inference

        net = load_official_checkpoint(self.checkpoint, maxdisp=self.maxdisp, align_corners=self.align_corners)
        self.variant = net.variant
        return optimize_for_inference(net)

    def settings(self) -> dict[str, Any]:
        return {"variant": self.variant, "maxdisp": self.maxdisp, "align_corners": self.align_corners}

    def default_name(self) -> str:
        return self.kind + option_suffix(DEFAULTS, {"maxdisp": self.maxdisp, "align_corners": self.align_corners})

    @property
    def needs_right_image(self) -> bool:
        return True

    def forward(self, net, frames: Sequence[Frame], device: str) -> np.ndarray:
        import torch

        from scadc.inputs.psmnet import normalize

        def images(key: str) -> torch.Tensor:
            stack = np.stack([getattr(f, key) for f in frames])  # [B, H, W, 3] uint8
            return normalize(torch.from_numpy(stack).to(device).permute(0, 3, 1, 2))

        disp = net(images("rgb_left"), images("rgb_right"))[:, 0].float().cpu().numpy()
        return np.stack([disparity_to_depth(d, f.focal, f.baseline) for d, f in zip(disp, frames, strict=True)])
