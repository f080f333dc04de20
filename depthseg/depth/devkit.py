"""What the KITTI devkits do before and while they score a map: hole filling, the D1 outlier rate, the crop.

Everything here reproduces behaviour of KITTI's own C++ devkits (read in their sources, reimplemented here); the
evaluation and the ``sgbm`` source's ``fill=background`` use these functions and no other copy.

**Two hole fills.** Both devkits densify a submitted map with ``interpolateBackground`` before scoring it, and
their code is the same apart from the space it works in:

1. each row: a gap between two estimates takes the *smaller* of its two bordering values; a gap at a row's start
   or end takes the nearest estimate of that row;
2. each column: the rows above the column's first estimate take that estimate, the rows below its last estimate
   take that one. A column gap (which after step 1 is a run of rows without any estimate) stays empty.

* The **depth** benchmark (``io_depth.h``, KITTI Depth Completion) works on depths: the smaller value is the
  *nearer* neighbour (:func:`fill_depth`). Depth metrics use this.
* The **stereo** benchmark (``io_disp.h``, stereo 2015) works on disparities: the smaller value is the *farther*
  neighbour (:func:`fill_disparity`). D1 uses this.

Pixels that the fill leaves empty keep 0 (the project's "unknown"). The devkits score such pixels with their
invalid marker, -1, as if it were an estimate: :func:`d1_counts` scores them as an estimate of -1 px (an outlier
only where ``|d_gt + 1|`` exceeds both thresholds, i.e. where the true disparity is above 2 px: ground truth nearer
than about 190 m at KITTI's focal length and baseline) and :func:`depthseg.depth.metrics.depth_errors` scores them
as -1 m (see there).

**D1** (stereo 2015): a pixel with ground truth is an outlier when ``|d - d_gt| > 3 px`` and ``> 5 % of d_gt``.
The benchmark pools pixels over all frames (outliers of all frames / ground-truth pixels of all frames);
:func:`d1_counts` returns both counts per image so that a caller can pool them or average per image.

**Crop.** KITTI Depth Completion's ``val_selection_cropped`` is the bottom-centre 1216x352 crop of each frame:
top = H - 352, left = (W - 1216) // 2 (:func:`kitti_crop`).

The functions take and return torch tensors (any device, any leading batch dimensions ``[..., H, W]``);
the hole fills also take numpy arrays and then return numpy arrays.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import TypeVar

import numpy as np
import torch

from depthseg.errors import DepthsegError

ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)

KITTI_CROP_HW = (352, 1216)  # KITTI Depth Completion val_selection_cropped: height, width
D1_ABS_PX = 3.0
D1_REL = 0.05
DEVKIT_INVALID = -1.0  # the devkits' value of a pixel without an estimate, scored like one


def _known(x: torch.Tensor) -> torch.Tensor:
    return torch.isfinite(x) & (x > 0)


def _nearest_known(known: torch.Tensor, dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Along ``dim``: index of the last known entry at or before each position (-1 if none) and of the first one
    at or after it (``n`` if none)."""
    n = known.shape[dim]
    shape = [1] * known.dim()
    shape[dim] = n
    idx = torch.arange(n, device=known.device).view(shape).expand_as(known)
    before = torch.where(known, idx, -1).cummax(dim).values
    after = (n - 1) - torch.where(known, (n - 1) - idx, -1).flip(dim).cummax(dim).values.flip(dim)
    return before, after


def _interpolate_background(x: torch.Tensor) -> torch.Tensor:
    """The devkits' ``interpolateBackground`` on ``[..., H, W]`` (value <= 0 or not finite = empty)."""
    H, W = x.shape[-2:]
    known = _known(x)
    if bool(known.all()):
        return x.clone()  # nothing to fill (a dense network output)
    # 1. rows: interior gaps take the smaller bordering value, row ends the nearest value
    left, right = _nearest_known(known, -1)
    lv = x.gather(-1, left.clamp(min=0))
    rv = x.gather(-1, right.clamp(max=W - 1))
    has_l, has_r = left >= 0, right < W
    gap = torch.where(has_l & has_r, torch.minimum(lv, rv), torch.where(has_l, lv, torch.where(has_r, rv, 0)))
    rows = torch.where(known, x, gap.to(x.dtype))
    # 2. columns: only above the first and below the last estimate (interior column gaps stay empty). After step 1
    # a row is either all known or all empty, so this works on whole rows.
    row_known = known.any(-1)  # [..., H]
    up, down = _nearest_known(row_known, -1)
    src = torch.where(up >= 0, torch.where(down < H, -1, up), torch.where(down < H, down, -1))  # row to copy, -1 = none
    src = torch.where(row_known, torch.arange(H, device=x.device), src)
    out = rows.gather(-2, src.clamp(min=0).unsqueeze(-1).expand(rows.shape))
    return torch.where((src >= 0).unsqueeze(-1), out, 0).to(x.dtype)


@contextmanager
def one_torch_thread() -> Iterator[None]:
    """Run torch single-threaded inside the block, then restore the thread count. One frame's elementwise work on the
    CPU gains nothing from threads and on a shared machine loses a lot (a 1242x375 fill on 2 busy cores: 26 ms with
    one thread, 316 ms with two)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _fill(x: ArrayT) -> ArrayT:
    if isinstance(x, np.ndarray):  # a single map on the CPU (the sgbm source's fill=background)
        t = torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))
        with one_torch_thread():
            return _interpolate_background(t).numpy()
    if not torch.is_floating_point(x):
        x = x.float()
    return _interpolate_background(x)


def fill_depth(depth: ArrayT) -> ArrayT:
    """KITTI **depth** devkit's hole filling (``io_depth.h``): a row gap takes the nearer neighbour's depth.

    Args:
        depth: ``[..., H, W]`` metres, <= 0 (or NaN) = unknown; numpy array or tensor (not modified).

    Returns:
        The filled map, same kind and shape (numpy: float32), 0 where the devkit leaves a hole (a run of rows with
        no estimate between rows that have one; everything when the map has no estimate).
    """
    return _fill(depth)


def fill_disparity(disp: ArrayT) -> ArrayT:
    """KITTI **stereo** devkit's hole filling (``io_disp.h``): a row gap takes the smaller disparity, i.e. the
    farther neighbour.

    Args:
        disp: ``[..., H, W]`` pixels, <= 0 (or NaN) = unknown; numpy array or tensor (not modified).

    Returns:
        The filled map, same kind and shape (numpy: float32), 0 where the devkit leaves a hole.
    """
    return _fill(disp)


def d1_counts(disp: torch.Tensor, gt_disp: torch.Tensor,
              mask: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """KITTI stereo 2015 D1 outliers and ground-truth pixels, per image.

    Every ground-truth pixel is scored, a missing estimate as the stereo devkit scores a pixel its fill left empty:
    as an estimate of -1 px (its invalid marker: ``disparityErrorsOutlier`` of ``evaluate_scene_flow.cpp``
    compares ``D_ipol.getDisp``, -1 there, with the ground truth), so it is an outlier only where the true
    disparity is above 2 px. Fill ``disp`` with :func:`fill_disparity` first for the benchmark's figure; without it
    every hole is scored that way. To score only the pixels with an estimate, put ``disp > 0`` into ``mask``.

    Args:
        disp: ``[..., H, W]`` estimated disparity, pixels, <= 0 or NaN = missing (scored as -1 px).
        gt_disp: ``[..., H, W]`` ground truth, pixels, 0 = none.
        mask: optional bool, broadcastable with them, restricting the pixels scored.

    Returns:
        ``(outliers, valid)``: int64 tensors of the broadcast leading shape. ``outliers / valid`` is the D1 of
        each image; sum both over images for the benchmark's pooled D1.
    """
    valid = gt_disp > 0
    if mask is not None:
        valid = valid & mask
    estimate = torch.where(_known(disp), disp, DEVKIT_INVALID)
    err = (estimate - gt_disp).abs()
    bad = valid & (err > D1_ABS_PX) & (err > D1_REL * gt_disp)
    return bad.sum((-2, -1)), valid.sum((-2, -1))


def d1_all(disp: ArrayT, gt_disp: ArrayT, mask: ArrayT | None = None) -> float:
    """D1 of one map as a share (0..1), NaN without ground truth; see :func:`d1_counts` (numpy or tensors)."""
    t = [torch.as_tensor(a) if a is not None else None for a in (disp, gt_disp, mask)]
    bad, valid = d1_counts(t[0].double(), t[1].double(), t[2])
    n = int(valid.sum())
    return float(bad.sum()) / n if n else float("nan")


def kitti_crop_box(height: int, width: int) -> tuple[int, int]:
    """``(top, left)`` of KITTI Depth Completion's 1216x352 bottom-centre crop of an ``height x width`` frame.

    Raises:
        DepthsegError: the frame is smaller than 1216x352.
    """
    h, w = KITTI_CROP_HW
    if height < h or width < w:
        raise DepthsegError(f"--crop kitti needs frames of at least {w}x{h}, got {width}x{height}")
    return height - h, (width - w) // 2


def kitti_crop(x: ArrayT) -> ArrayT:
    """The bottom-centre 1216x352 crop of ``[..., H, W]`` (top = H - 352, left = (W - 1216) // 2)."""
    top, left = kitti_crop_box(*x.shape[-2:])
    h, w = KITTI_CROP_HW
    return x[..., top:top + h, left:left + w]
