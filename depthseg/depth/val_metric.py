"""The depth metrics as a torchmetrics ``Metric``, for the engine's validation loop (per-image means, regions, DDP).

Example (a task's hooks)::

    def val_metrics(self):
        return {"depth": DepthErrorMetric(convention="kitti", regions=("all", "lower", "upper"))}

    def validation_step(self, model, batch, metrics):
        pred = model(batch["stereo"], batch["lidar"], batch["sparse"]).depth          # [B, 1, H, W] metres
        metrics["depth"].update(pred, batch["gt"], sparse_lidar=batch["sparse"])     # gt, sparse: metres

``compute()`` returns ``{"<region>/<metric>": scalar tensor}`` (logged by the engine as
``val/depth/lower/rmse_mm`` ...), plus ``<region>/n_frames`` and ``<region>/n_valid_px``. Every metric is the mean
over images of the per-image value (:func:`depthseg.depth.metrics.depth_errors`), over the images where it is
defined (the region has valid ground truth); the states are sums, reduced over processes by torchmetrics, so the
result does not depend on how the engine shards the (unpadded) validation set.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torchmetrics import Metric

from depthseg.depth.metrics import COMPLETENESS, HOLES, convention_of, depth_errors
from depthseg.geometry.regions import REGIONS, stacked_region_masks


class DepthErrorMetric(Metric):
    """Per-image means of the KITTI / SCADC depth metrics over a validation set, by scene region.

    Args:
        convention: ``"kitti"`` (default), ``"ssdc"`` or ``"scadc"`` (:mod:`depthseg.depth.metrics`).
        holes: ``"devkit"`` (default: holes filled as the KITTI depth devkit fills them, every gt pixel scored) or
            ``"estimated"`` (errors over pixels with an estimate only).
        regions: any of ``"all"``, ``"lower"``, ``"upper"`` (:mod:`depthseg.geometry.regions`); ``lower`` and
            ``upper`` need ``sparse_lidar`` in :meth:`update`.
        metrics: the metric names to keep (default: all of the convention's, with the completeness).
    """

    is_differentiable = False
    higher_is_better = None  # errors fall, deltas and completeness rise
    full_state_update = False

    def __init__(self, convention: str = "kitti", holes: str = "devkit", regions: Sequence[str] = REGIONS,
                 metrics: Sequence[str] | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        self.convention = convention_of(convention)
        if holes not in HOLES:
            raise ValueError(f"unknown holes mode {holes!r}; valid: {', '.join(HOLES)}")
        self.holes = holes
        self.regions = tuple(regions)
        unknown = [r for r in self.regions if r not in REGIONS]
        if not self.regions or unknown:
            raise ValueError(f"regions must be some of {', '.join(REGIONS)}, got {', '.join(self.regions)}")
        names = self.convention.metric_names() + COMPLETENESS
        self.metric_keys = tuple(metrics) if metrics is not None else names
        bad = [m for m in self.metric_keys if m not in names]
        if bad:
            raise ValueError(f"unknown metric(s) {', '.join(bad)} for convention {self.convention.name!r}; "
                             f"valid: {', '.join(names)}")
        R, K = len(self.regions), len(self.metric_keys)
        self.add_state("sums", torch.zeros(R, K, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("frames", torch.zeros(R, K, dtype=torch.int64), dist_reduce_fx="sum")
        self.add_state("valid_px", torch.zeros(R, dtype=torch.int64), dist_reduce_fx="sum")

    def update(self, pred: torch.Tensor, gt: torch.Tensor, sparse_lidar: torch.Tensor | None = None,
               mask: torch.Tensor | None = None) -> None:
        """Add a batch.

        Args:
            pred: ``[B, 1, H, W]`` or ``[B, H, W]`` estimated depth, metres, <= 0 = unknown.
            gt: the same shape, ground-truth depth, metres, 0 = none.
            sparse_lidar: the same shape, the input lidar (metres, 0 = none) that defines lower and upper;
                needed unless ``regions == ("all",)``.
            mask: optional bool, the same shape, restricting the pixels scored (e.g. a crop's padding).
        """
        if pred.dim() == 4:
            pred, gt = pred[:, 0], gt[:, 0]
            sparse_lidar = sparse_lidar[:, 0] if sparse_lidar is not None and sparse_lidar.dim() == 4 else sparse_lidar
            mask = mask[:, 0] if mask is not None and mask.dim() == 4 else mask
        if pred.dim() != 3 or gt.shape != pred.shape:
            raise ValueError(f"pred and gt must be [B, 1, H, W] or [B, H, W] alike, got {tuple(pred.shape)} and "
                             f"{tuple(gt.shape)}")
        if sparse_lidar is None:
            if self.regions != ("all",):
                raise ValueError("regions lower/upper need sparse_lidar")
            regions = torch.ones_like(pred, dtype=torch.bool)[:, None]
        else:
            regions = stacked_region_masks(sparse_lidar, self.regions)  # [B, R, H, W]
        if mask is not None:
            regions = regions & mask[:, None]
        errors = depth_errors(pred[:, None], gt[:, None], regions, self.convention, self.holes)  # [B, R] each
        values = torch.stack([errors[k] for k in self.metric_keys], dim=-1).to(torch.float64)  # [B, R, K]
        ok = torch.isfinite(values)
        self.sums += torch.where(ok, values, 0).sum(0)
        self.frames += ok.sum(0)
        self.valid_px += errors["n_valid_px"].sum(0)

    def compute(self) -> dict[str, torch.Tensor]:
        """``{"<region>/<metric>": mean over images, "<region>/n_frames", "<region>/n_valid_px"}``; NaN where no
        image had the metric defined."""
        means = self.sums / self.frames.to(torch.float64)
        out: dict[str, torch.Tensor] = {}
        for i, region in enumerate(self.regions):
            for j, key in enumerate(self.metric_keys):
                out[f"{region}/{key}"] = means[i, j]
            out[f"{region}/n_frames"] = self.frames[i].max()
            out[f"{region}/n_valid_px"] = self.valid_px[i]
        return out
