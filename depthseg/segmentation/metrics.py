"""Segmentation scores: confusion matrices (torchmetrics), per-class IoU, mIoU, pixel accuracy, per scene region.

One :class:`SegMetrics` serves both in-training validation (through the engine's ``val_metrics`` hook; its states
are sums, so torchmetrics reduces them over DDP ranks) and ``depthseg evaluate-seg``. The scores themselves come
from a confusion matrix by :func:`scores_from_confusion`, a pure function the report and the tests call too.

Conventions (as the Cityscapes and KITTI benchmarks):

* ``confusion[i, j]``: pixels of ground-truth class ``i`` predicted as ``j``; ground-truth ``ignore_index`` pixels
  are left out (whatever the prediction there).
* ``IoU_c = TP / (TP + FP + FN)``; a class absent from both ground truth and prediction has no IoU (``None``):
  it is excluded from the mean and listed in ``excluded``. A class predicted but absent from the ground truth
  scores 0 and counts (the benchmark ``miou``).
* ``miou_fixed`` is the mean over a fixed class list (:func:`fixed_list_scores`), by default the classes with
  ground-truth pixels (:func:`gt_classes`): it depends on the labels only, so every model scored on the same frames
  is averaged over the same classes, and a stray prediction of a class absent from the ground truth (listed in
  ``stray``) costs that model its false positives but adds no 0 to its mean.
* ``pixel_accuracy = trace / sum`` over the labelled pixels.
* Regions (``depthseg/geometry/regions.py``): ``upper`` is above each column's top lidar return, ``lower`` the rest.
  ``miou_populated`` of a region is the mean IoU over the classes holding at least 1 % of the region's labelled
  pixels (a region's plain mIoU is noisy when most classes are rare there).

All values are fractions 0..1.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TypedDict

import numpy as np
import torch
from torchmetrics import Metric
from torchmetrics.functional.classification import multiclass_confusion_matrix

from depthseg.io.labels import IGNORE_INDEX, NUM_CLASSES, TRAIN_CLASS_NAMES

REGION_NAMES = ("upper", "lower")
POPULATED_FRACTION = 0.01


class FixedListScores(TypedDict):
    """:func:`fixed_list_scores`' result."""

    classes: list[int]
    class_list_names: list[str]
    miou_fixed: float | None
    excluded_fixed: list[str]
    stray: list[str]


class Scores(FixedListScores):
    """:func:`scores_from_confusion`'s result (fractions 0..1, None where undefined)."""

    miou: float | None
    pixel_accuracy: float | None
    iou: dict[str, float | None]
    excluded: list[str]
    pixels: int
    confusion: list[list[int]]


class RegionScores(Scores, total=False):
    """A region's scores: :class:`Scores` plus the populated-class mean (``populated_fraction`` given)."""

    miou_populated: float | None
    populated: list[str]


class Summary(Scores):
    """:meth:`SegMetrics.summary`: the whole image's scores and each region's (None without lidar masks)."""

    regions: dict[str, RegionScores] | None


def _matrix(confusion: np.ndarray | torch.Tensor | Sequence, num_classes: int) -> np.ndarray:
    cm = confusion.detach().cpu().numpy() if isinstance(confusion, torch.Tensor) else np.asarray(confusion)
    cm = cm.astype(np.int64)
    if cm.shape != (num_classes, num_classes):
        raise ValueError(f"confusion matrix of shape {cm.shape} for {num_classes} classes")
    return cm


def gt_classes(confusion: np.ndarray | torch.Tensor | Sequence) -> list[int]:
    """The fixed class list of a confusion matrix: the classes (train ids) with ground-truth pixels, sorted."""
    cm = _matrix(confusion, len(confusion))
    return [int(c) for c in np.flatnonzero(cm.sum(axis=1) > 0)]


def fixed_list_scores(confusion: np.ndarray | torch.Tensor | Sequence, classes: Sequence[int],
                      class_names: Sequence[str] = TRAIN_CLASS_NAMES) -> FixedListScores:
    """Mean IoU over a fixed class list.

    Args:
        confusion: ``[C, C]`` pixel counts, rows ground truth, columns prediction.
        classes: the list, class indices (train ids); e.g. :func:`gt_classes` of the whole split's matrix, so that
            another model (or a region, a resample) is scored on the same classes.
        class_names: ``C`` names.

    Returns:
        ``{"classes": [int] (sorted), "class_list_names": [names], "miou_fixed": float | None, "excluded_fixed":
        [names of the classes outside the list], "stray": [names outside the list that the model predicted]}``.
        A class of the list with neither ground-truth nor predicted pixels here has no IoU and is left out of
        ``miou_fixed`` (it cannot happen on the matrix the list was taken from); ``None`` when none is left.
    """
    cm = _matrix(confusion, len(class_names))
    listed = sorted({int(c) for c in classes})
    if any(c < 0 or c >= len(class_names) for c in listed):
        raise ValueError(f"class list {listed} outside 0..{len(class_names) - 1}")
    tp, gt, pred = np.diag(cm), cm.sum(axis=1), cm.sum(axis=0)
    union = gt + pred - tp
    ious = [tp[c] / union[c] for c in listed if union[c] > 0]
    outside = [c for c in range(len(class_names)) if c not in set(listed)]
    return {
        "classes": listed,
        "class_list_names": [class_names[c] for c in listed],
        "miou_fixed": float(np.mean(ious)) if ious else None,
        "excluded_fixed": [class_names[c] for c in outside],
        "stray": [class_names[c] for c in outside if pred[c] > 0],
    }


def scores_from_confusion(confusion: np.ndarray | torch.Tensor, class_names: Sequence[str] = TRAIN_CLASS_NAMES,
                          populated_fraction: float | None = None,
                          classes: Sequence[int] | None = None) -> RegionScores:
    """Scores of one confusion matrix.

    Args:
        confusion: ``[C, C]`` pixel counts, rows ground truth, columns prediction.
        class_names: ``C`` names, the keys of ``iou``.
        populated_fraction: when given, also ``miou_populated`` over the classes with at least this share of the
            labelled pixels (and ``populated``, their names).
        classes: the fixed class list of ``miou_fixed`` (default: :func:`gt_classes` of ``confusion``).

    Returns:
        ``{"miou", "pixel_accuracy", "iou": {name: value | None}, "excluded": [names], "pixels": int,
        "confusion": [[int]]}`` plus :func:`fixed_list_scores`' keys (``classes``, ``class_list_names``,
        ``miou_fixed``, ``excluded_fixed``, ``stray``) and, with ``populated_fraction``, ``"miou_populated"``,
        ``"populated"``; ``miou`` and ``pixel_accuracy`` are ``None`` when no pixel is labelled.
    """
    C = len(class_names)
    cm = _matrix(confusion, C)
    tp = np.diag(cm)
    gt = cm.sum(axis=1)
    pred = cm.sum(axis=0)
    union = gt + pred - tp
    total = int(cm.sum())
    iou = {name: (float(tp[c] / union[c]) if union[c] > 0 else None) for c, name in enumerate(class_names)}
    present = [v for v in iou.values() if v is not None]
    out: RegionScores = {
        "miou": float(np.mean(present)) if present and total else None,
        "pixel_accuracy": float(tp.sum() / total) if total else None,
        "iou": iou,
        "excluded": [name for name, v in iou.items() if v is None],
        "pixels": total,
        **fixed_list_scores(cm, gt_classes(cm) if classes is None else classes, class_names),
    }
    if populated_fraction is not None:
        populated = [name for c, name in enumerate(class_names) if total and gt[c] >= populated_fraction * total]
        out["miou_populated"] = float(np.mean([iou[n] for n in populated])) if populated else None
        out["populated"] = populated
    out["confusion"] = cm.tolist()
    return out


class SegMetrics(Metric):
    """Confusion matrices of a segmentation over the whole image and the upper / lower scene.

    Use it as any torchmetrics metric::

        m = SegMetrics(num_classes=19, ignore_index=255)
        m.update(pred, target, upper_mask)   # pred, target [B,H,W] int train ids; upper_mask [B,H,W] bool | None
        m.compute()   # {"miou", "pixel_accuracy", "upper_miou", "upper_miou_populated", ...}: scalar tensors
        m.summary()   # the full nested result (per-class IoU, excluded classes, confusion), JSON-ready

    ``pred`` may also be logits ``[B,C,H,W]`` (argmax is taken). ``compute()`` returns only scalars (NaN where a
    score is undefined) so the engine can log them as ``val/<name>/<key>``; the region keys are present once an
    ``update`` carried an ``upper_mask``.

    Args:
        num_classes: classes of the prediction (19 for the Cityscapes train ids).
        ignore_index: ground-truth label that is not scored.
        class_names: names of the classes (default: the Cityscapes train classes when ``num_classes`` is 19).
        populated_fraction: share of a region's labelled pixels a class needs to count in ``miou_populated``.
        score: when given (a key of the full ``compute()`` result, e.g. ``"miou"``), ``compute()`` returns that one
            scalar: the form a training's validation value takes (``val/miou``).
    """

    full_state_update = False
    is_differentiable = False
    higher_is_better = True

    def __init__(self, num_classes: int = NUM_CLASSES, ignore_index: int = IGNORE_INDEX,
                 class_names: Sequence[str] | None = None, populated_fraction: float = POPULATED_FRACTION,
                 score: str | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        if class_names is None:
            class_names = TRAIN_CLASS_NAMES if num_classes == NUM_CLASSES else [str(c) for c in range(num_classes)]
        if len(class_names) != num_classes:
            raise ValueError(f"{len(class_names)} class names for {num_classes} classes")
        self.num_classes, self.ignore_index = num_classes, ignore_index
        self.class_names = tuple(class_names)
        self.populated_fraction = populated_fraction
        self.score = score
        zeros = torch.zeros(num_classes, num_classes, dtype=torch.long)
        self.add_state("confusion", default=zeros.clone(), dist_reduce_fx="sum")
        self.add_state("confusion_upper", default=zeros.clone(), dist_reduce_fx="sum")
        self.add_state("confusion_lower", default=zeros.clone(), dist_reduce_fx="sum")
        # images that came with / without an upper-scene mask: regions are scored only when every image had one
        self.add_state("images_with_mask", default=torch.zeros((), dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("images_without_mask", default=torch.zeros((), dtype=torch.long), dist_reduce_fx="sum")

    def update(self, pred: torch.Tensor, target: torch.Tensor, upper_mask: torch.Tensor | None = None) -> None:
        """Add a batch.

        Args:
            pred: ``[B,H,W]`` predicted train ids, or ``[B,C,H,W]`` logits.
            target: ``[B,H,W]`` ground-truth train ids, ``ignore_index`` = not labelled.
            upper_mask: ``[B,H,W]`` bool, True in the upper scene; None when the frames have no lidar.
        """
        if pred.ndim == target.ndim + 1:
            pred = pred.argmax(dim=1)
        if pred.shape != target.shape:
            raise ValueError(f"prediction of shape {tuple(pred.shape)} for a target of shape {tuple(target.shape)}")
        pred, target = pred.long(), target.long()
        bad = (target != self.ignore_index) & ((target < 0) | (target >= self.num_classes))
        if bool(bad.any()):
            raise ValueError(f"target holds labels {torch.unique(target[bad])[:5].tolist()} outside 0.."
                             f"{self.num_classes - 1} and the ignore label {self.ignore_index}")
        if bool(((pred < 0) | (pred >= self.num_classes)).any()):
            raise ValueError(f"prediction holds labels outside 0..{self.num_classes - 1}")
        self.confusion += self._confusion(pred, target)
        images = torch.tensor(target.shape[0] if target.ndim == 3 else 1, device=target.device)
        if upper_mask is None:
            self.images_without_mask += images
            return
        if upper_mask.shape != target.shape:
            raise ValueError(f"upper mask of shape {tuple(upper_mask.shape)} for a target of shape "
                             f"{tuple(target.shape)}")
        upper = upper_mask.bool()
        ignore = torch.full_like(target, self.ignore_index)
        self.confusion_upper += self._confusion(pred, torch.where(upper, target, ignore))
        self.confusion_lower += self._confusion(pred, torch.where(upper, ignore, target))
        self.images_with_mask += images

    def _confusion(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return multiclass_confusion_matrix(pred, target, self.num_classes, ignore_index=self.ignore_index,
                                           validate_args=False).long()

    def _has_regions(self) -> bool:
        with_mask, without = int(self.images_with_mask), int(self.images_without_mask)
        if with_mask and without:
            raise ValueError(f"{with_mask} images came with an upper-scene mask and {without} without: the regions "
                             f"would cover only part of the frames")
        return with_mask > 0

    def compute(self) -> dict[str, torch.Tensor] | torch.Tensor:
        """Scalar scores: ``miou``, ``pixel_accuracy`` and, with masks, ``{upper,lower}_{miou,miou_populated,
        pixel_accuracy}`` (float tensors, NaN where undefined); only the ``score`` one when that is set."""
        result = self._nested()
        flat = {"miou": result["miou"], "pixel_accuracy": result["pixel_accuracy"]}
        for region, scores in (result.get("regions") or {}).items():
            for key in ("miou", "miou_populated", "pixel_accuracy"):
                flat[f"{region}_{key}"] = scores[key]
        values = {k: torch.tensor(math.nan if v is None else v, dtype=torch.float64) for k, v in flat.items()}
        if self.score is None:
            return values
        if self.score not in values:
            raise ValueError(f"SegMetrics score {self.score!r}: not one of {', '.join(values)}")
        return values[self.score]

    def summary(self) -> Summary:
        """The full result, synchronised over DDP ranks like ``compute``: the keys of
        :func:`scores_from_confusion` plus ``regions: {upper, lower}`` (each with ``miou_populated``) or
        ``regions: None`` when the images had no masks."""
        with self.sync_context(should_sync=self._to_sync, should_unsync=self._should_unsync):
            return self._nested()

    def _nested(self) -> Summary:
        result = scores_from_confusion(self.confusion, self.class_names)
        regions = None
        if self._has_regions():
            regions = {name: scores_from_confusion(getattr(self, f"confusion_{name}"), self.class_names,
                                                   self.populated_fraction) for name in REGION_NAMES}
        return {**result, "regions": regions}
