"""Validation metrics of a training run from a confusion matrix (torchmetrics; reduced across processes).

The full evaluation (per-class IoU, regions, ``metrics.json``) is ``depthseg evaluate-seg``; during training
the engine logs these as ``val/miou`` and ``val/pixel_accuracy``.
"""

from __future__ import annotations

import torch
from torchmetrics import Metric

from depthseg.segmentation.transforms import IGNORE


class ConfusionMetric(Metric):
    """mIoU or pixel accuracy from a ``[C, C]`` confusion matrix (rows: ground truth), ignoring label 255.

    ``miou`` is the mean IoU over the classes present in the ground truth or the prediction (a class absent
    from both has no IoU and is left out of the mean, not counted as 0).

    Args:
        num_classes: C. kind: ``miou`` or ``pixel_accuracy``.
    """

    full_state_update = False

    def __init__(self, num_classes: int = 19, kind: str = "miou") -> None:
        super().__init__()
        if kind not in ("miou", "pixel_accuracy"):
            raise ValueError(f"kind must be miou or pixel_accuracy, got {kind!r}")
        self.num_classes, self.kind = num_classes, kind
        self.add_state("confusion", default=torch.zeros(num_classes, num_classes, dtype=torch.int64),
                       dist_reduce_fx="sum")

    def update(self, pred: torch.Tensor, target: torch.Tensor) -> None:
        """``pred`` and ``target``: ``[B, H, W]`` class indices (target 255 = ignore)."""
        keep = target != IGNORE
        t, p = target[keep].long(), pred[keep].long()
        self.confusion += torch.bincount(t * self.num_classes + p, minlength=self.num_classes ** 2).view(
            self.num_classes, self.num_classes)

    def compute(self) -> torch.Tensor:
        cm = self.confusion.double()
        if self.kind == "pixel_accuracy":
            return cm.diag().sum() / cm.sum().clamp_min(1)
        union = cm.sum(0) + cm.sum(1) - cm.diag()
        present = union > 0
        if not present.any():
            return torch.tensor(0.0, dtype=torch.float64)
        return (cm.diag()[present] / union[present]).mean()
