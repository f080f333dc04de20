"""Score depth maps of one or more sources against a dataset's ground truth (``depthseg evaluate-depth``).

Ground truth kinds (a folder of KITTI depth PNGs in the dataset):

* ``groundtruth``: KITTI Depth Completion's semi-dense lidar ground truth (``OUT/groundtruth/<id>.png``); it
  exists only where the lidar reaches, so the upper scene has (almost) none.
* ``dense``: full-frame ground truth of the synthetic world (``OUT/<DENSE_GT_DIR>/<id>.png``, 0 for sky); with it
  the upper-scene rows report the scene completeness.

Every metric of :mod:`depthseg.depth.metrics` is computed per image, per convention (kitti, scadc) and per
region (all, lower, upper; :mod:`depthseg.depth.regions`), then averaged over images. ``d1_all`` (on
disparities through each frame's calibration, d = f * B / z) is added to every region of both conventions.

Holes (pixels without an estimate), ``holes=``:

* ``skip`` (default): the error metrics are taken over the pixels with an estimate, and ``completeness`` (share of
  valid gt pixels with an estimate) stands beside them; D1-all counts a hole as an outlier.
* ``fill``: each map's holes are first filled the KITTI stereo devkit's way (:func:`fill_holes`: background
  interpolation along rows on the disparity), and every valid gt pixel is scored, as the KITTI benchmark scores an
  incomplete submission. ``completeness`` is then 1 wherever the map had any estimate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from depthseg.data.layout import DatasetLayout, ground_truth_hint
from depthseg.depth.metrics import CONVENTIONS, d1_all, depth_metrics, mean_over_images
from depthseg.depth.regions import REGIONS, region_masks
from depthseg.depth.stereo import fill_background
from depthseg.errors import DepthsegError, require_file
from depthseg.geometry.disparity import depth_to_disparity, disparity_to_depth
from depthseg.io.depth_png import read_depth_png

# Kinds of ground truth and where a dataset keeps them (see depthseg.data.layout).
GT_FOLDERS = {"groundtruth": DatasetLayout.groundtruth, "dense": DatasetLayout.dense}
GT_TITLES = {"groundtruth": "KITTI (lidar) ground truth", "dense": "dense ground truth"}
HOLES = ("skip", "fill")


def fill_holes(depth: np.ndarray, focal: float, baseline: float) -> np.ndarray:
    """A depth map with its holes filled as the KITTI stereo devkit fills a submitted disparity map.

    The depth is turned into disparity (d = f * B / z), filled by
    :func:`depthseg.depth.stereo.fill_background` (a gap in a row takes the farther of its two bordering
    estimates, a row end the nearest one) and turned back into depth.

    Args:
        depth: ``[H, W]`` metres, 0 = unknown.
        focal: pixels; baseline: metres.

    Returns:
        ``[H, W] float32`` metres, dense unless the map had no estimate at all.
    """
    return disparity_to_depth(fill_background(depth_to_disparity(depth, focal, baseline)), focal, baseline)


def frame_calib(layout: DatasetLayout, frame_id: str) -> tuple[float, float]:
    """``(focal, baseline)`` of a frame: pixels, metres."""
    calib = layout.read_calib(frame_id)
    return calib.focal, calib.baseline


def gt_path(layout: DatasetLayout, gt: str, frame_id: str) -> Path:
    """Path of a frame's ground truth of kind ``gt`` (``groundtruth`` or ``dense``)."""
    if gt not in GT_FOLDERS:
        raise DepthsegError(f"unknown ground truth {gt!r}; valid: {', '.join(GT_FOLDERS)}")
    return GT_FOLDERS[gt](layout, frame_id)


def check_sources(layout: DatasetLayout, names: Sequence[str]) -> None:
    """Refuse a source whose folder ``OUT/depth/<name>`` does not exist, listing those that do."""
    for name in names:
        if not (layout.root / "depth" / name).is_dir():
            have = sorted(p.name for p in (layout.root / "depth").glob("*") if p.is_dir())
            raise DepthsegError(f"{layout.root / 'depth' / name}: no maps of source {name!r} "
                                f"(have: {', '.join(have) or 'none'}; run `depthseg depth --source ...`)")


def frame_metrics(pred: np.ndarray, gt: np.ndarray, sparse_lidar: np.ndarray, focal: float,
                  baseline: float) -> dict[str, dict[str, dict[str, float]]]:
    """All metrics of one map: ``{convention: {region: {metric: value}}}``.

    Args:
        pred: ``[H, W]`` estimate, metres, 0 = unknown.
        gt: ``[H, W]`` ground truth, metres, 0 = none.
        sparse_lidar: ``[H, W]`` the frame's velodyne_raw (metres), which defines the regions.
        focal: pixels; baseline: metres (for D1-all on disparities).
    """
    masks = region_masks(sparse_lidar)
    disp, gt_disp = depth_to_disparity(pred, focal, baseline), depth_to_disparity(gt, focal, baseline)
    out: dict[str, dict[str, dict[str, float]]] = {}
    for cname, conv in CONVENTIONS.items():
        valid = conv.valid(gt)
        out[cname] = {}
        for region in REGIONS:
            m = depth_metrics(pred, gt, conv, masks[region])
            m["d1_all"] = d1_all(disp, np.where(valid, gt_disp, 0), masks[region])
            out[cname][region] = m
    return out


def evaluate_depth(layout: DatasetLayout, sources: Sequence[str], frame_ids: Sequence[str], gt: str = "groundtruth",
                   progress: bool = True, holes: str = "skip") -> dict[str, Any]:
    """Evaluate the maps ``OUT/depth/<source>/<id>.png`` of each source on the given frames.

    With ``holes="skip"`` the error metrics are over the pixels with an estimate, ``completeness`` beside them;
    with ``holes="fill"`` each map is first filled by :func:`fill_holes` and every valid gt pixel is scored.

    Frames without ground truth of that kind are skipped and listed under ``"without_gt"`` (KITTI Depth
    Completion annotates frames 5 to n-6 of a drive only, so some KITTI Semantics frames have none).

    Returns:
        ``{"gt", "holes", "frames", "without_gt", "sources": {name: {"mean": {conv: {region: metrics}},
        "per_frame": {id: {conv: {region: metrics}}}}}}``; means are per-image means over ``frames``.

    Raises:
        DepthsegError: no frame has ground truth, or a missing source folder, map, lidar map or calibration
            (naming the file).
    """
    if holes not in HOLES:
        raise DepthsegError(f"unknown holes mode {holes!r}; valid: {', '.join(HOLES)}")
    check_sources(layout, sources)
    without_gt = [f for f in frame_ids if not gt_path(layout, gt, f).is_file()]
    frame_ids = [f for f in frame_ids if f not in set(without_gt)]
    if not frame_ids:
        folder = gt_path(layout, gt, "x").parent
        raise DepthsegError(f"{folder}: none of the {len(without_gt)} frames has {GT_TITLES[gt]} "
                            f"({ground_truth_hint(layout, gt)})")
    per: dict[str, dict[str, Any]] = {s: {} for s in sources}
    for fid in tqdm(frame_ids, desc="evaluate-depth", unit="frame", disable=None if progress else True):
        g = read_depth_png(require_file(gt_path(layout, gt, fid), f"{gt} ground truth"))
        lidar = read_depth_png(require_file(layout.velodyne_raw(fid), "velodyne_raw (defines the regions)"))
        focal, baseline = frame_calib(layout, fid)
        for s in sources:
            p = read_depth_png(require_file(layout.depth(s, fid), f"depth map of source {s!r}"))
            if p.shape != g.shape:
                raise DepthsegError(f"{layout.depth(s, fid)}: shape {p.shape} differs from the ground truth's "
                                    f"{g.shape}")
            if holes == "fill":
                p = fill_holes(p, focal, baseline)
            per[s][fid] = frame_metrics(p, g, lidar, focal, baseline)
    result: dict[str, Any] = {"gt": gt, "holes": holes, "frames": list(frame_ids), "without_gt": without_gt,
                              "sources": {}}
    for s in sources:
        frames = per[s]
        mean = {c: {r: mean_over_images([frames[f][c][r] for f in frame_ids]) for r in REGIONS} for c in CONVENTIONS}
        result["sources"][s] = {"mean": mean, "per_frame": frames}
    return result


def _fmt(v: float, scale: float = 1.0) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    v = v * scale
    return f"{v:.0f}" if abs(v) >= 1000 else f"{v:.4g}"


TABLE_COLUMNS = {
    "kitti": ("rmse_mm", "mae_mm", "irmse_per_km", "imae_per_km", "abs_rel", "delta1", "completeness",
              "completeness_delta1", "d1_all"),
    "scadc": ("rmse_m", "mae_m", "irmse_per_m", "imae_per_m", "abs_rel", "sq_rel", "delta1", "delta2", "delta3"),
}


def format_table(result: dict[str, Any]) -> str:
    """Plain-text tables (one per convention) of the per-image means; shares (delta, completeness, D1) in %.

    The header says which pixels the errors are over (``result["holes"]``, ``skip`` when absent).
    """
    lines = [f"ground truth: {result['gt']}, {len(result['frames'])} frames (per-image means; shares in %)"]
    if result.get("holes", "skip") == "fill":
        lines.append("holes filled KITTI-devkit style (background interpolation) before scoring: errors over "
                     "every gt pixel")
    else:
        lines.append("errors over pixels with an estimate; completeness = share of gt pixels with an estimate; "
                     "d1_all counts a missing estimate as bad")
    if result.get("without_gt"):
        lines.append(f"skipped {len(result['without_gt'])} frame(s) without {GT_TITLES[result['gt']]}: "
                     + ", ".join(result["without_gt"][:8]) + (" ..." if len(result["without_gt"]) > 8 else ""))
    pct = {"delta1", "delta2", "delta3", "completeness", "completeness_delta1", "d1_all"}
    width = max([len(s) for s in result["sources"]] + [6])
    for conv, cols in TABLE_COLUMNS.items():
        lines.append("")
        lines.append(f"[{conv}] " + ("valid gt > 0.1 m" if conv == "kitti" else "valid 0 < gt <= 50 m"))
        head = f"{'source':<{width}}  {'region':<6}  " + "  ".join(f"{c:>11}" for c in cols)
        lines.append(head)
        for s, data in result["sources"].items():
            for region in REGIONS:
                m = data["mean"][conv][region]
                cells = [_fmt(m.get(c, math.nan), 100.0 if c in pct else 1.0) for c in cols]
                lines.append(f"{s:<{width}}  {region:<6}  " + "  ".join(f"{c:>11}" for c in cells))
    return "\n".join(lines)


def to_json(obj: Any) -> Any:
    """Replace NaN and inf by None recursively (strict JSON)."""
    if isinstance(obj, dict):
        return {k: to_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_json(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
