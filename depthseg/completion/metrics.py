"""Validation metrics of SCADC training (torchmetrics, so the engine reduces them across processes).

* :class:`RegionRMSE`: RMSE in metres over valid target pixels (> 0), pooled over every pixel of the validation
  set (not a per-image mean), for the whole frame, the lower scene and the upper scene.
* :class:`ConfidenceSummary`: M_lidar's standard deviation and its mean in the lower and upper scene.
"""

from __future__ import annotations

import torch
from torchmetrics import Metric

REGION_KEYS = ("all", "lower", "upper")


class RegionRMSE(Metric):
    """RMSE (metres) of a depth map against the target, for ``all``, ``lower`` and ``upper`` pixels."""

    full_state_update = False

    def __init__(self) -> None:
        super().__init__()
        self.add_state("sq", default=torch.zeros(3, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("n", default=torch.zeros(3, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, pred: torch.Tensor, target: torch.Tensor, upper: torch.Tensor) -> None:
        """``pred``, ``target`` ``[B,1,H,W]`` metres (target 0 = unknown); ``upper`` ``[B,1,H,W]`` bool."""
        valid = target > 0
        err = (pred.double() - target.double()) ** 2
        for i, region in enumerate((valid, valid & ~upper, valid & upper)):
            self.sq[i] += err[region].sum()
            self.n[i] += region.sum()

    def compute(self) -> dict[str, torch.Tensor]:
        rmse = torch.sqrt(self.sq / self.n.clamp(min=1))
        rmse = torch.where(self.n > 0, rmse, torch.full_like(rmse, float("nan")))
        return {k: rmse[i].float() for i, k in enumerate(REGION_KEYS)}


class ConfidenceSummary(Metric):
    """``std`` of M_lidar over every pixel, and its mean over the ``lower`` and ``upper`` scene."""

    full_state_update = False

    def __init__(self) -> None:
        super().__init__()
        for name in ("s1", "s2", "n", "lower_sum", "lower_n", "upper_sum", "upper_n"):
            self.add_state(name, default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, confidence: torch.Tensor, upper: torch.Tensor) -> None:
        c = confidence.double()
        self.s1 += c.sum()
        self.s2 += (c * c).sum()
        self.n += c.numel()
        self.lower_sum += c[~upper].sum()
        self.lower_n += (~upper).sum()
        self.upper_sum += c[upper].sum()
        self.upper_n += upper.sum()

    def compute(self) -> dict[str, torch.Tensor]:
        mean = self.s1 / self.n.clamp(min=1)
        var = (self.s2 / self.n.clamp(min=1) - mean * mean).clamp(min=0)
        return {"std": var.sqrt().float(), "mean": mean.float(),
                "lower": (self.lower_sum / self.lower_n.clamp(min=1)).float(),
                "upper": (self.upper_sum / self.upper_n.clamp(min=1)).float()}
