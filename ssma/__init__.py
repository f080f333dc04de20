"""SSMA: AdapNet++ encoders fused by SSMA blocks (Valada et al., IJCV 2019). Pure model package (torch,
torchvision); never imports ``depthseg``.

Public API: :func:`adapnet_pp` and :func:`ssma` build the models; :class:`AdapNetPP`, :class:`SSMA` and the blocks
(:mod:`ssma.backbone`, :mod:`ssma.easpp`, :mod:`ssma.encoder`, :mod:`ssma.decoder`, :mod:`ssma.fusion`) build
them from parts.
"""

from ssma.backbone import WeightsUnavailableError, count_parameters
from ssma.models import SSMA, AdapNetPP, adapnet_pp, build_encoder, ssma

__all__ = ["SSMA", "AdapNetPP", "WeightsUnavailableError", "adapnet_pp", "build_encoder", "count_parameters", "ssma"]
