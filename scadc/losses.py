"""SCADC's training losses: L = L1 + L2 + L3 + w_c Lc (one term per stage, plus the confidence term; w_c = 1 as
released), and the guiding confidence M_g.

* Li = MSE(S_i, D_gt) over pixels whose target is > 0 (released and paper).
* Lc = MSE(M_lidar, M_g), over pixels where M_g > 0 (released, ``pixels="masked"``) or over every pixel (the
  paper's formula, ``pixels="all"``; this also teaches M_lidar to be 0 far from the lidar).
* M_g: the lidar mask filtered with an un-normalised 3x3 Gaussian whose centre is 1 (``exp(-d^2 / 2 sigma^2)``),
  clipped at 1. sigma 0.6 is the released value (neighbours 0.249 and 0.062); sigma about 0.85 halves at 1 px, as
  the paper describes.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F  # noqa: N812 (the PyTorch convention)

from scadc.model import SCADCOutput


def guide_kernel(sigma: float) -> torch.Tensor:
    """``[3,3]`` un-normalised Gaussian, centre 1."""
    d2 = torch.tensor([[2.0, 1.0, 2.0], [1.0, 0.0, 1.0], [2.0, 1.0, 2.0]])
    return torch.exp(-d2 / (2.0 * sigma * sigma))


def guide_confidence(sparse: torch.Tensor, sigma: float = 0.6) -> torch.Tensor:
    """M_g of a sparse lidar map.

    Args:
        sparse: ``[..., H, W]`` metres, 0 = no return (any leading dims).
        sigma: pixels.

    Returns:
        the same shape, float in [0, 1]: 1 on lidar pixels, decaying over their 8 neighbours, 0 elsewhere.
    """
    shape = sparse.shape
    mask = (sparse > 0).to(torch.float32).reshape(-1, 1, *shape[-2:])
    kernel = guide_kernel(sigma).to(mask.device).view(1, 1, 3, 3)
    return F.conv2d(mask, kernel, padding=1).clamp(max=1.0).reshape(shape)


def _masked_mse(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    valid = valid.to(pred.dtype)
    return ((pred - target) ** 2 * valid).sum() / valid.sum().clamp(min=1.0)


def scadc_loss(out: SCADCOutput, target: torch.Tensor, guide: torch.Tensor,
               pixels: str = "masked", stage_weights: tuple[float, ...] | None = None,
               confidence_weight: float = 1.0) -> dict[str, torch.Tensor]:
    """The released loss, every term named.

    Args:
        out: the network's output.
        target: ``[B,1,H,W]`` ground-truth depth, metres, 0 = unknown.
        guide: ``[B,1,H,W]`` M_g (:func:`guide_confidence`).
        pixels: ``"masked"`` (Lc where M_g > 0, released) or ``"all"`` (the paper).
        stage_weights: one weight per stage (default all 1, as released).
        confidence_weight: the weight of Lc in ``total`` (1 as released); ``lc`` itself is logged unweighted.

    Returns:
        ``{"l1": ..., "l2": ..., "lc": ..., "total": ...}`` (one ``l<k>`` per stage), each a scalar tensor;
        a batch without any valid target gives 0 for the depth terms, never NaN.
    """
    if pixels not in ("masked", "all"):
        raise ValueError(f"scadc_loss: pixels {pixels!r}, use 'masked' or 'all'")
    weights = stage_weights or (1.0,) * len(out.stages)
    if len(weights) != len(out.stages):
        raise ValueError(f"scadc_loss: {len(weights)} stage weights for {len(out.stages)} stages")
    valid = target > 0
    terms: dict[str, torch.Tensor] = {}
    total = out.depth.new_zeros(())
    for k, (stage, w) in enumerate(zip(out.stages, weights), start=1):
        terms[f"l{k}"] = _masked_mse(stage, target, valid)
        total = total + w * terms[f"l{k}"]
    cmask = guide > 0 if pixels == "masked" else torch.ones_like(guide, dtype=torch.bool)
    terms["lc"] = _masked_mse(out.confidence, guide, cmask)
    terms["total"] = total + confidence_weight * terms["lc"]
    return terms


def sigma_for_half_at_one_pixel() -> float:
    """The sigma whose 3x3 guide falls to 0.5 at 1 px: ``1 / sqrt(2 ln 2)`` = 0.849."""
    return 1.0 / math.sqrt(2.0 * math.log(2.0))
