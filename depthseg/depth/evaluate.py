"""Score depth maps of one or more sources against a dataset's ground truth (``depthseg evaluate-depth``).

Ground truth kinds (a folder of KITTI depth PNGs in the dataset):

* ``groundtruth``: KITTI Depth Completion's semi-dense lidar ground truth (``OUT/groundtruth/<id>.png``); it
  exists only where the lidar reaches, so the upper scene has (almost) none.
* ``dense``: full-frame ground truth of the synthetic world (``OUT/<DENSE_GT_DIR>/<id>.png``, 0 for sky); with it
  the upper-scene rows report the scene completeness.

Three tables (:data:`TABLES`), each for three regions (all, lower, upper; :mod:`depthseg.geometry.regions`):

* ``kitti``, the KITTI way: depth metrics as the KITTI **depth** devkit computes them (holes filled by its
  ``interpolateBackground``, the nearer neighbour, then every gt pixel scored) and D1 as the **stereo** devkit
  computes it (its fill, the smaller disparity, on the disparities d = f * B / z), pooled over the pixels of all
  frames (``d1_pooled``, the benchmark's figure) and as a per-image mean (``d1_all``).
* ``over_estimated``: errors and D1 over the pixels with an estimate only, printed with ``completeness``.
* ``scadc``: SCADC's released metric (0 < gt <= 50 m, metres), on the depth-devkit-filled maps.

**Every source is averaged over the same frames.** A row's per-image means are over the frames where every
evaluated source has the row's metrics defined (valid ground truth in the region and, for ``over_estimated``, at
least one estimate there); the frame count and the pixel counts (valid gt, scored) stand in every row and in
``metrics.json``, and the frames left out of a row are listed there.

``crop="kitti"`` scores KITTI Depth Completion's ``val_selection_cropped`` region (the bottom-centre 1216x352,
:func:`depthseg.depth.devkit.kitti_crop`), cropping before filling as the devkit sees a cropped submission.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypedDict

import numpy as np
import torch
from tqdm import tqdm

from depthseg.data.layout import DatasetLayout, ground_truth_hint
from depthseg.depth.devkit import d1_counts, fill_disparity, kitti_crop, one_torch_thread
from depthseg.depth.metrics import KITTI, SCADC, depth_errors
from depthseg.errors import DepthsegError, require_file
from depthseg.geometry.disparity import depth_to_disparity
from depthseg.geometry.regions import REGIONS, stacked_region_masks
from depthseg.io.depth_png import read_depth_png

# Kinds of ground truth and where a dataset keeps them (see depthseg.data.layout).
GT_FOLDERS = {"groundtruth": DatasetLayout.groundtruth, "dense": DatasetLayout.dense}
GT_TITLES = {"groundtruth": "KITTI (lidar) ground truth", "dense": "dense ground truth"}
CROPS = ("none", "kitti")

TABLES = {
    "kitti": "the KITTI way: depth metrics as the KITTI depth devkit (holes filled by io_depth.h's "
             "interpolateBackground: a row gap takes the nearer neighbour's depth), every gt pixel > 0 scored; D1 as "
             "the KITTI stereo devkit (io_disp.h's fill: the smaller disparity, i.e. the farther neighbour), "
             "d1_pooled over the pixels of all frames (the benchmark's figure), d1_all per-image mean",
    "over_estimated": "over estimated pixels only (KITTI validity, no fill): errors and D1 over the gt pixels that "
                      "have an estimate; rewards abstaining, read it with completeness",
    "scadc": "SCADC's released metric: valid 0 < gt <= 50 m, metres, every gt pixel scored after the depth "
             "devkit's fill",
}
TABLE_COLUMNS = {
    "kitti": ("n_frames", "n_valid_px", "rmse_mm", "mae_mm", "irmse_per_km", "imae_per_km", "silog",
              "sq_rel_devkit", "abs_rel", "delta1", "d1_pooled", "d1_all", "completeness"),
    "over_estimated": ("n_frames", "n_valid_px", "n_scored_px", "rmse_mm", "mae_mm", "irmse_per_km",
                       "imae_per_km", "abs_rel", "delta1", "d1_all", "completeness", "completeness_delta1"),
    "scadc": ("n_frames", "n_valid_px", "rmse_m", "mae_m", "irmse_per_m", "imae_per_m", "abs_rel",
              "sq_rel_eigen_m", "delta1", "delta2", "delta3"),
}
PERCENT = {"delta1", "delta2", "delta3", "completeness", "completeness_delta1", "d1_all", "d1_pooled"}
FRAME_COUNTS = ("n_valid_px", "n_scored_px", "n_unfilled_px", "d1_outliers_px", "d1_valid_px")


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
    """All metrics of one map: ``{table: {region: {metric: value}}}`` (tables of :data:`TABLES`).

    Args:
        pred: ``[H, W]`` estimate, metres, 0 = unknown.
        gt: ``[H, W]`` ground truth, metres, 0 = none.
        sparse_lidar: ``[H, W]`` the frame's velodyne_raw (metres), which defines the regions.
        focal: pixels; baseline: metres (for D1 on disparities).

    Returns:
        Per table and region the metrics of :func:`depthseg.depth.metrics.depth_errors`, ``d1_all`` and the D1
        counts ``d1_outliers_px`` / ``d1_valid_px`` (not for ``scadc``), NaN where undefined.
    """
    p = torch.as_tensor(pred, dtype=torch.float64)
    g = torch.as_tensor(gt, dtype=torch.float64)
    masks = stacked_region_masks(torch.as_tensor(sparse_lidar))  # [R, H, W]
    disp = torch.from_numpy(depth_to_disparity(pred, focal, baseline)).double()
    gt_disp = torch.from_numpy(depth_to_disparity(gt, focal, baseline)).double()
    gt_disp = torch.where(KITTI.valid(g), gt_disp, 0.0)
    tables = {
        "kitti": (depth_errors(p, g, masks, KITTI, "devkit"), d1_counts(fill_disparity(disp), gt_disp, masks)),
        "over_estimated": (depth_errors(p, g, masks, KITTI, "estimated"), d1_counts(disp, gt_disp, masks & (disp > 0))),
        "scadc": (depth_errors(p, g, masks, SCADC, "devkit"), None),
    }
    out: dict[str, dict[str, dict[str, float]]] = {}
    for name, (errors, d1) in tables.items():
        out[name] = {}
        for i, region in enumerate(REGIONS):
            m = {k: (int(v[i]) if k.startswith("n_") else float(v[i])) for k, v in errors.items()}
            if d1 is not None:
                bad, n = int(d1[0][i]), int(d1[1][i])
                m.update(d1_all=bad / n if n else math.nan, d1_outliers_px=bad, d1_valid_px=n)
            out[name][region] = m
    return out


def defined(m: Mapping[str, float]) -> bool:
    """Whether a frame's row has metrics: valid gt in the region and at least one scored pixel."""
    return m["n_valid_px"] > 0 and m["n_scored_px"] > 0


def mean_over_frames(per_frame: Mapping[str, Mapping[str, float]], frames: Sequence[str]) -> dict[str, float]:
    """Per-image means over ``frames`` of one source's row, with the row's counts.

    Counts (``n_*_px``, D1's) are summed; ``n_frames`` = len(frames); ``d1_pooled`` = D1 outliers / D1 pixels over
    all the frames. Metrics NaN on a frame (e.g. SILog where nothing has a logarithm) are left out of their mean.
    """
    out: dict[str, float] = {"n_frames": len(frames)}
    keys = list(next(iter(per_frame.values()), {}))
    for key in keys:
        vals = np.array([per_frame[f][key] for f in frames], np.float64)
        if key in FRAME_COUNTS:
            out[key] = int(vals.sum())
        else:
            ok = np.isfinite(vals)
            out[key] = float(vals[ok].mean()) if ok.any() else math.nan
    if "d1_valid_px" in out:
        out["d1_pooled"] = out["d1_outliers_px"] / out["d1_valid_px"] if out["d1_valid_px"] else math.nan
    return out


def _frame_results(layout: DatasetLayout, sources: Sequence[str], gt: str, fid: str,
                   crop: str) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
    """:func:`frame_metrics` of every source on one frame (maps read, checked and cropped here)."""
    out = {}
    g = read_depth_png(require_file(gt_path(layout, gt, fid), f"{gt} ground truth"))
    lidar = read_depth_png(require_file(layout.velodyne_raw(fid), "velodyne_raw (defines the regions)"))
    focal, baseline = frame_calib(layout, fid)
    full = g.shape
    if crop == "kitti":
        try:
            g, lidar = kitti_crop(g), kitti_crop(lidar)
        except DepthsegError as e:
            raise DepthsegError(f"{gt_path(layout, gt, fid)}: {e}") from None
    for s in sources:
        p = read_depth_png(require_file(layout.depth(s, fid), f"depth map of source {s!r}"))
        if crop == "kitti" and p.shape == full:
            p = kitti_crop(p)  # a full-frame map; one already cropped to 1216x352 is taken as it is
        if p.shape != g.shape:
            raise DepthsegError(f"{layout.depth(s, fid)}: shape {p.shape} differs from the ground truth's "
                                f"{g.shape}")
        out[s] = frame_metrics(p, g, lidar, focal, baseline)
    return out


#: metric name -> value (NaN, None in metrics.json, where undefined), of one table and region
Metrics = dict[str, float]


class FrameSet(TypedDict):
    """The frames a (table, region) mean is over: the same for every source."""

    n_frames: int
    left_out: list[str]


class SourceEvaluation(TypedDict):
    """One source's scores: ``mean`` table -> region -> metrics, ``per_frame`` frame -> table -> region -> metrics."""

    mean: dict[str, dict[str, Metrics]]
    per_frame: dict[str, dict[str, dict[str, Metrics]]]


class DepthEvaluation(TypedDict):
    """What :func:`evaluate_depth` returns and ``evaluate-depth`` writes as ``metrics.json``."""

    gt: str
    crop: str
    frames: list[str]
    without_gt: list[str]
    tables: dict[str, str]
    frame_sets: dict[str, dict[str, FrameSet]]
    sources: dict[str, SourceEvaluation]


def evaluate_depth(layout: DatasetLayout, sources: Sequence[str], frame_ids: Sequence[str], gt: str = "groundtruth",
                   progress: bool = True, crop: str = "none") -> DepthEvaluation:
    """Evaluate the maps ``OUT/depth/<source>/<id>.png`` of each source on the given frames.

    Frames without ground truth of that kind are skipped and listed under ``"without_gt"`` (KITTI Depth
    Completion annotates frames 5 to n-6 of a drive only, so some KITTI Semantics frames have none).

    Returns:
        :class:`DepthEvaluation`: ``{"gt", "crop", "frames", "without_gt", "tables": {table: description},
        "frame_sets": {table: {region: {"n_frames", "left_out"}}},
        "sources": {name: {"mean": {table: {region: metrics}}, "per_frame": {id: {table: {region: metrics}}}}}}``;
        the means of a (table, region) row are over the same frames for every source (``frame_sets``).

    Raises:
        DepthsegError: no frame has ground truth, or a missing source folder, map, lidar map or calibration
            (naming the file), or an unknown crop.
    """
    if crop not in CROPS:
        raise DepthsegError(f"unknown crop {crop!r}; valid: {', '.join(CROPS)}")
    check_sources(layout, sources)
    without_gt = [f for f in frame_ids if not gt_path(layout, gt, f).is_file()]
    frame_ids = [f for f in frame_ids if f not in set(without_gt)]
    if not frame_ids:
        folder = gt_path(layout, gt, "x").parent
        raise DepthsegError(f"{folder}: none of the {len(without_gt)} frames has {GT_TITLES[gt]} "
                            f"({ground_truth_hint(layout, gt)})")
    per: dict[str, dict[str, Any]] = {s: {} for s in sources}
    # one thread: a frame's three tables took 4.7x the CPU time with two threads on 2 busy cores
    with one_torch_thread():
        for fid in tqdm(frame_ids, desc="evaluate-depth", unit="frame", disable=None if progress else True):
            for s, metrics in _frame_results(layout, sources, gt, fid, crop).items():
                per[s][fid] = metrics
    frame_sets: dict[str, dict[str, Any]] = {}
    means: dict[str, dict[str, dict[str, Any]]] = {s: {} for s in sources}
    for table in TABLES:
        frame_sets[table] = {}
        for s in sources:
            means[s][table] = {}
        for region in REGIONS:
            common = [f for f in frame_ids if all(defined(per[s][f][table][region]) for s in sources)]
            frame_sets[table][region] = {"n_frames": len(common),
                                         "left_out": [f for f in frame_ids if f not in set(common)]}
            for s in sources:
                means[s][table][region] = mean_over_frames({f: per[s][f][table][region] for f in frame_ids}, common)
    return {"gt": gt, "crop": crop, "frames": list(frame_ids), "without_gt": without_gt, "tables": dict(TABLES),
            "frame_sets": frame_sets,
            "sources": {s: {"mean": means[s], "per_frame": per[s]} for s in sources}}


def _fmt(v: float | None, scale: float = 1.0) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, int):
        return str(v)
    v = v * scale
    return f"{v:.0f}" if abs(v) >= 1000 else f"{v:.4g}"


def format_table(result: DepthEvaluation) -> str:
    """Plain-text tables (one per table of :data:`TABLES`) of the per-image means; shares in %."""
    crop = " (KITTI 1216x352 bottom-centre crop)" if result.get("crop") == "kitti" else ""
    lines = [f"ground truth: {result['gt']}{crop}, {len(result['frames'])} frames; per-image means over the same "
             "frames for every source (n_frames), pixel counts summed over them; shares in %"]
    if result.get("without_gt"):
        lines.append(f"skipped {len(result['without_gt'])} frame(s) without {GT_TITLES[result['gt']]}: "
                     + ", ".join(result["without_gt"][:8]) + (" ..." if len(result["without_gt"]) > 8 else ""))
    width = max([len(s) for s in result["sources"]] + [6])
    for table, cols in TABLE_COLUMNS.items():
        lines += ["", f"[{table}] {result['tables'][table]}"]
        left_out = {r: v["left_out"] for r, v in result["frame_sets"][table].items() if v["left_out"]}
        for region, ids in left_out.items():
            lines.append(f"  {region}: {len(ids)} frame(s) left out (no valid gt there, or a source without any "
                         "estimate there)")
        heads = [f"{c:>{max(len(c), 9)}}" for c in cols]
        lines.append(f"{'source':<{width}}  {'region':<6}  " + "  ".join(heads))
        for s, data in result["sources"].items():
            for region in REGIONS:
                m = data["mean"][table][region]
                cells = [_fmt(m.get(c, math.nan), 100.0 if c in PERCENT else 1.0) for c in cols]
                lines.append(f"{s:<{width}}  {region:<6}  "
                             + "  ".join(f"{x:>{len(h)}}" for x, h in zip(cells, heads, strict=True)))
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
