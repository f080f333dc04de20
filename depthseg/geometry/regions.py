"""Lower and upper scene: where the lidar reaches, and above it.

The upper scene of a frame is every pixel above its column's top-most lidar return in the sparse
``velodyne_raw`` map; the lower scene is the rest. Columns without any return take the top row of the nearest
columns that have one (linear interpolation, rounded half to even; the end columns take the nearest one), so a few
empty columns do not turn into full-height stripes.

The functions work on torch tensors ``[..., H, W]`` (a batch on any device, for in-training validation) and on
numpy arrays, returning the same kind as they are given.
"""

from __future__ import annotations

import numpy as np
import torch

REGIONS = ("all", "lower", "upper")


def _top_lidar_row(hit: torch.Tensor) -> torch.Tensor:
    H, W = hit.shape[-2:]
    has = hit.any(-2)
    top = hit.to(torch.uint8).argmax(-2).to(torch.float64)  # first True of each column
    cols = torch.arange(W, device=hit.device).expand_as(has)
    left = torch.where(has, cols, -1).cummax(-1).values  # nearest column with a return, at or left of each
    right = (W - 1) - torch.where(has, (W - 1) - cols, -1).flip(-1).cummax(-1).values.flip(-1)
    has_l, has_r = left >= 0, right < W
    tl = top.gather(-1, left.clamp(min=0))
    tr = top.gather(-1, right.clamp(max=W - 1))
    span = (right - left).clamp(min=1).to(torch.float64)
    mid = tl + (tr - tl) * (cols - left).to(torch.float64) / span
    interp = torch.where(has_l & has_r, mid, torch.where(has_l, tl, tr))
    out = torch.round(interp).to(torch.int64)
    none = ~has.any(-1, keepdim=True)  # no return in the whole image
    return torch.where(none, torch.full_like(out, H), out)


def top_lidar_row(sparse_depth: torch.Tensor | np.ndarray) -> torch.Tensor | np.ndarray:
    """Per column, the row of the top-most lidar return.

    Args:
        sparse_depth: ``[..., H, W]`` projected lidar, metres, 0 = no return.

    Returns:
        ``[..., W] int64`` row index; H for every column of an image without any return.
    """
    if isinstance(sparse_depth, np.ndarray):
        return _top_lidar_row(torch.from_numpy(sparse_depth > 0)).numpy()
    return _top_lidar_row(sparse_depth > 0)


def upper_scene_mask(sparse_depth: torch.Tensor | np.ndarray) -> torch.Tensor | np.ndarray:
    """``[..., H, W] bool``: True above each column's top-most lidar return (that row itself is lower)."""
    t = torch.from_numpy(np.asarray(sparse_depth)) if isinstance(sparse_depth, np.ndarray) else sparse_depth
    H = t.shape[-2]
    rows = torch.arange(H, device=t.device).view(H, 1)
    upper = rows < _top_lidar_row(t > 0).unsqueeze(-2)
    return upper.numpy() if isinstance(sparse_depth, np.ndarray) else upper


def region_masks(sparse_depth: torch.Tensor | np.ndarray) -> dict[str, torch.Tensor | np.ndarray]:
    """``{"all", "lower", "upper"}`` -> ``[..., H, W] bool`` masks of a frame (or a batch)."""
    upper = upper_scene_mask(sparse_depth)
    all_ = np.ones_like(upper) if isinstance(upper, np.ndarray) else torch.ones_like(upper)
    return {"all": all_, "lower": ~upper, "upper": upper}


def stacked_region_masks(sparse_depth: torch.Tensor, regions: tuple[str, ...] = REGIONS) -> torch.Tensor:
    """``[..., R, H, W] bool``: the masks of ``regions`` stacked before the image dimensions.

    With maps ``[B, 1, H, W]`` and a sparse map ``[B, H, W]`` this gives ``[B, R, H, W]``, which
    :func:`depthseg.depth.metrics.depth_errors` broadcasts against the maps to score every region at once.
    """
    masks = region_masks(sparse_depth)
    unknown = [r for r in regions if r not in masks]
    if unknown:
        raise ValueError(f"unknown region(s) {', '.join(unknown)}; valid: {', '.join(REGIONS)}")
    return torch.stack([torch.as_tensor(masks[r]) for r in regions], dim=-3)
