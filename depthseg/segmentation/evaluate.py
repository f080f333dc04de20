"""Score segmentations of a dataset split (``depthseg evaluate-seg``): metrics.json, tables, saved predictions.

The core, :func:`evaluate_predictions`, takes frames that already hold a prediction (:class:`EvalFrame`), so it is
tested with hand-made maps; :func:`dataset_frames_for` reads labels and lidar from a dataset and asks a predictor
(the checkpoint glue of :mod:`depthseg.segmentation.inference`) for each frame's prediction.

``DIR/metrics.json`` (fractions 0..1; ``None``/null where a score is undefined)::

    {"kind": "depthseg evaluate-seg", "version": 1,
     "checkpoint": str | null, "data": str (absolute), "split": str, "depth": source folder | null,
     "encoding": str | null, "num_classes": 19, "ignore_index": 255, "class_names": [19 names],
     "miou": float, "pixel_accuracy": float, "iou": {name: float | null}, "excluded": [names], "pixels": int,
     "classes": [train ids with ground-truth pixels], "class_list_names": [their names],
     "miou_fixed": float (mean IoU over "classes"), "excluded_fixed": [names outside "classes"],
     "stray": [names outside "classes" that the model predicted],
     "confusion": [[int] * 19] * 19 (rows ground truth, columns prediction),
     "regions": {"upper": {same keys + "miou_populated", "populated"}, "lower": {...}} | null (no lidar),
     "per_drive": {drive: {"all": [[int]], "upper": [[int]], "lower": [[int]]}} (the frames' raw drives, or
                  their ids where the dataset records none; "upper"/"lower" only with regions; summed: "confusion"),
     "frames": [ids], "drives": [raw drives of the frames] | null, "predictions": "pred" | null,
     "scales": [test-time scales, e.g. [1.0]] | null, "flip": bool | null (the views the predictions averaged,
               :mod:`depthseg.segmentation.multiscale`; null for saved predictions),
     "model": {"step", "arch", "modality", "second_input" (an SSMA's second branch: depth, or rgb for the RGB-only
               control of two RGB experts; null otherwise), "backbone", "depth_source" (trained on), "encoding",
               "resize", "data", "train_split", "trained_drives"} | null (saved predictions)}

``miou`` is the benchmark convention (a class predicted but absent from the ground truth scores 0), ``miou_fixed``
the mean over the classes of the ground truth, the same for every model scored on these frames (a region's lists are
its own); ``per_drive`` lets the report resample drives (:mod:`depthseg.report.bootstrap`).

With ``save_predictions``: ``DIR/pred/<id>.png`` (train ids, uint8, the size of the label) and
``DIR/pred_color/<id>.png`` (Cityscapes palette).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from depthseg.data.layout import DatasetLayout
from depthseg.errors import DepthsegError, KittiFormatError
from depthseg.geometry.regions import upper_scene_mask
from depthseg.io.atomic import atomic_write_png
from depthseg.io.depth_png import read_depth_png
from depthseg.io.images import read_png_unchanged
from depthseg.io.labels import IGNORE_INDEX, NUM_CLASSES, TRAIN_CLASS_NAMES, colorize_train_ids
from depthseg.segmentation.metrics import REGION_NAMES, SegMetrics, Summary

KIND = "depthseg evaluate-seg"
VERSION = 1
MARKER = "metrics.json"  # every evaluation folder holds it: the only kind of folder --overwrite replaces
PRED_DIR, PRED_COLOR_DIR = "pred", "pred_color"


class EvaluationResult(Summary):
    """:func:`evaluate_predictions`' result: the scores, each drive's confusion matrices (``{group: {"all",
    "upper", "lower": [[int]]}}``) and the frame ids in order."""

    per_drive: dict[str, dict[str, list[list[int]]]]
    frames: list[str]


class SegEvaluation(EvaluationResult):
    """``metrics.json`` of ``evaluate-seg`` (the module doc lists every key): the result and where it came from."""

    kind: str
    version: int
    checkpoint: str | None
    data: str | None
    split: str | None
    depth: str | None
    encoding: str | None
    num_classes: int
    ignore_index: int
    class_names: list[str]
    drives: list[str] | None
    model: dict[str, Any] | None
    predictions: str | None
    scales: list[float] | None
    flip: bool | None


@dataclass(frozen=True)
class EvalFrame:
    """One scored frame.

    Attributes:
        frame_id: dataset id, e.g. ``000002_10``.
        pred: ``[H, W]`` predicted train ids (0..C-1).
        label: ``[H, W]`` ground-truth train ids, 255 = ignore.
        upper: ``[H, W] bool`` upper-scene mask (above the lidar's top line), None without lidar.
        group: the unit the report resamples, the frame's raw drive; None: the frame is its own group.
    """

    frame_id: str
    pred: np.ndarray
    label: np.ndarray
    upper: np.ndarray | None = None
    group: str | None = None


def evaluate_predictions(frames: Iterable[EvalFrame], num_classes: int = NUM_CLASSES,
                         class_names: Sequence[str] | None = None,
                         on_frame: Callable[[EvalFrame], None] | None = None) -> EvaluationResult:
    """Accumulate the frames' confusion matrices and score them.

    Args:
        frames: the frames, each once.
        num_classes, class_names: as :class:`SegMetrics`.
        on_frame: called with each frame after it is scored (e.g. to save its prediction).

    Returns:
        :meth:`SegMetrics.summary` plus ``"frames"`` (the ids in order) and ``"per_drive"``: ``{group: {"all",
        "upper", "lower": [[int]]}}`` (each frame's ``group``, or its id; the regions only when the frames have
        masks), sorted by group, whose sum is ``"confusion"``.
    """
    metric = SegMetrics(num_classes=num_classes, ignore_index=IGNORE_INDEX, class_names=class_names)
    per_group: dict[str, SegMetrics] = {}
    ids: list[str] = []
    for frame in frames:
        pred, label = np.asarray(frame.pred), np.asarray(frame.label)
        if pred.shape != label.shape:
            raise DepthsegError(f"frame {frame.frame_id}: prediction {pred.shape} and label {label.shape} differ "
                                f"in size")
        upper = None if frame.upper is None else torch.from_numpy(np.asarray(frame.upper, dtype=bool))[None]
        group = frame.frame_id if frame.group is None else str(frame.group)
        if group not in per_group:
            per_group[group] = SegMetrics(num_classes=num_classes, ignore_index=IGNORE_INDEX,
                                          class_names=class_names)
        try:
            per_group[group].update(torch.from_numpy(pred.astype(np.int64))[None],
                                    torch.from_numpy(label.astype(np.int64))[None], upper)
        except ValueError as e:
            raise DepthsegError(f"frame {frame.frame_id}: {e}") from None
        ids.append(frame.frame_id)
        if on_frame is not None:
            on_frame(frame)
    if not ids:
        raise DepthsegError("no frame to evaluate")
    if len(set(ids)) != len(ids):
        raise DepthsegError("a frame id was scored twice")
    for group_metric in per_group.values():  # the total is the sum of the groups' sum states
        metric.merge_state(group_metric)
    try:
        result = metric.summary()
    except ValueError as e:  # frames with and frames without lidar
        raise DepthsegError(str(e)) from None
    keys = ("all", *REGION_NAMES) if result["regions"] is not None else ("all",)
    per_drive = {
        group: {key: getattr(per_group[group], "confusion" if key == "all" else f"confusion_{key}").tolist()
                for key in keys}
        for group in sorted(per_group)}
    return {**result, "per_drive": per_drive, "frames": ids}


def frame_drives(layout: DatasetLayout, ids: Sequence[str]) -> list[str] | None:
    """The raw drives the frames come from (:meth:`DatasetLayout.recorded_drive`), sorted; None when the dataset
    does not record them for every frame."""
    drives = [layout.recorded_drive(fid) for fid in ids]
    return None if any(d is None for d in drives) else sorted(set(drives))


def evaluation_record(result: EvaluationResult, *, data: str | Path | None, split: str | None,
                      checkpoint: str | Path | None, depth: str | None, encoding: str | None, predictions: bool,
                      class_names: Sequence[str] = TRAIN_CLASS_NAMES, drives: Sequence[str] | None = None,
                      model: dict | None = None, views: dict | None = None) -> SegEvaluation:
    """``metrics.json``'s content: :func:`evaluate_predictions`' result with what the report needs to find the
    images, labels and depth maps again."""
    return {
        "kind": KIND,
        "version": VERSION,
        "checkpoint": None if checkpoint is None else str(Path(checkpoint).resolve()),
        "data": None if data is None else str(Path(data).resolve()),
        "split": split,
        "depth": depth,
        "encoding": encoding,
        "num_classes": len(class_names),
        "ignore_index": IGNORE_INDEX,
        "class_names": list(class_names),
        **result,  # its last key is "frames"
        "frames": list(result["frames"]),
        "drives": None if drives is None else list(drives),
        "model": model,
        "predictions": PRED_DIR if predictions else None,
        "scales": None if views is None else list(views["scales"]),
        "flip": None if views is None else bool(views["flip"]),
    }


class PredictionWriter:
    """Writes ``pred/<id>.png`` (train ids, uint8) and ``pred_color/<id>.png`` (palette) into a folder."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)

    def __call__(self, frame: EvalFrame) -> None:
        ids = np.asarray(frame.pred).astype(np.uint8)
        atomic_write_png(self.folder / PRED_DIR / f"{frame.frame_id}.png", ids)
        color = colorize_train_ids(ids)
        atomic_write_png(self.folder / PRED_COLOR_DIR / f"{frame.frame_id}.png", color[..., ::-1].copy())


def read_train_ids(path: str | Path) -> np.ndarray:
    """A dataset's ``semantic/<id>.png`` or a saved prediction: ``[H, W] uint8`` train ids (255 = ignore)."""
    ids = read_png_unchanged(path)
    if ids.dtype != np.uint8 or ids.ndim != 2:
        raise KittiFormatError(path, f"train-id PNG must be one-channel uint8, got {ids.dtype} with shape "
                                     f"{ids.shape}")
    bad = (ids >= NUM_CLASSES) & (ids != IGNORE_INDEX)
    if bad.any():
        raise KittiFormatError(path, f"values {np.unique(ids[bad])[:5].tolist()} are not train ids (0..18, 255 = "
                                     f"ignore); Cityscapes label ids?")
    return ids


def upper_mask_of(layout: DatasetLayout, frame_id: str) -> np.ndarray | None:
    """The frame's upper-scene mask from its ``velodyne_raw`` map; None when the dataset has no lidar at all
    (e.g. Cityscapes)."""
    path = layout.velodyne_raw(frame_id)
    if not path.is_file() and not path.parent.is_dir():
        return None
    return upper_scene_mask(read_depth_png(path))


# A predictor maps (layout, frame id, label shape) to [H, W] train ids; inference.FramePredictor is one.
PredictFn = Callable[[DatasetLayout, str, tuple[int, int]], np.ndarray]
# A batch predictor maps (layout, frame ids, their label shapes) to their [H, W] train ids in one pass;
# inference.FramePredictor.predict_frames is one (``evaluate-seg --batch``).
BatchPredictFn = Callable[[DatasetLayout, Sequence[str], Sequence[tuple[int, int]]], Sequence[np.ndarray]]


def dataset_frames_for(layout: DatasetLayout, ids: Sequence[str], predictor: PredictFn | BatchPredictFn,
                       groups: Mapping[str, str] | None = None, batch: int | None = None) -> Iterator[EvalFrame]:
    """Frames of a dataset with the predictor's prediction, its label, its upper-scene mask and its group
    (``groups[id]``, e.g. its drive; without ``groups`` each frame is its own).

    Args:
        predictor: a :data:`PredictFn`; with ``batch``, a :data:`BatchPredictFn` given up to ``batch`` frames a call.
    """
    step = batch or 1
    for start in range(0, len(ids), step):
        chunk = list(ids[start:start + step])
        labels = [read_train_ids(layout.semantic(fid)) for fid in chunk]
        shapes = [label.shape for label in labels]
        preds = predictor(layout, chunk, shapes) if batch else [predictor(layout, chunk[0], shapes[0])]
        for fid, label, pred in zip(chunk, labels, preds):
            yield EvalFrame(fid, pred, label, upper_mask_of(layout, fid), None if groups is None else groups[fid])


def evaluate_to_folder(layout: DatasetLayout, ids: Sequence[str], predictor: PredictFn | BatchPredictFn,
                       out: str | Path, *, split: str | None, checkpoint: str | Path | None = None,
                       depth: str | None = None, encoding: str | None = None, save_predictions: bool = False,
                       overwrite: bool = False, progress: bool = True, model: dict | None = None,
                       batch: int | None = None, views: dict | None = None) -> dict:
    """Score the frames and publish ``out`` (``metrics.json``, ``table.txt``, optional ``pred/``, ``pred_color/``)
    atomically; an existing evaluation folder is replaced only with ``overwrite``.

    Args:
        model: what the checkpoint says about the model (recorded as ``model``), e.g.
            :attr:`depthseg.segmentation.inference.FramePredictor.info` with ``trained_drives``.
        batch: ``predictor`` is a :data:`BatchPredictFn` given this many frames a call (see
            :func:`dataset_frames_for`).
        views: the test-time views the predictions were made with, recorded as ``scales`` and ``flip``
            (:meth:`depthseg.segmentation.multiscale.Views.record`); None: unknown (saved predictions).

    Returns:
        the ``metrics.json`` record.
    """
    from tqdm import tqdm

    from depthseg.io.atomic import atomic_write_json, atomic_write_text
    from depthseg.io.staging import StagedDir

    stage = StagedDir(out, overwrite, marker=MARKER, tool="evaluate-seg")
    try:
        writer = PredictionWriter(stage.path) if save_predictions else None
        by_frame = {fid: layout.recorded_drive(fid) for fid in ids}
        groups = None if any(d is None for d in by_frame.values()) else by_frame  # else: a group a frame
        frames = tqdm(dataset_frames_for(layout, ids, predictor, groups, batch), total=len(ids),
                      desc="evaluate-seg", unit="frame", disable=not progress)
        result = evaluate_predictions(frames, on_frame=writer)
        record = evaluation_record(result, data=layout.root, split=split, checkpoint=checkpoint, depth=depth,
                                   encoding=encoding, predictions=save_predictions,
                                   drives=None if groups is None else sorted(set(groups.values())), model=model,
                                   views=views)
        atomic_write_text(stage.path / "table.txt", format_table(result) + "\n")
        atomic_write_json(stage.path / MARKER, record)
        stage.publish()
    except BaseException:
        stage.discard()
        raise
    return record


def _pct(v: float | None) -> str:
    return "    -" if v is None else f"{100 * v:5.1f}"


def format_table(result: dict) -> str:
    """Per-class IoU (whole image, upper, lower scene) and the summary rows, in percent."""
    names = list(result["iou"])
    regions = result.get("regions")
    cols = ["all", *(REGION_NAMES if regions else ())]
    scores = {"all": result, **(regions or {})}
    width = max(len(n) for n in [*names, "pixel accuracy", "mIoU (fixed list)"])
    lines = [f"{'IoU %':<{width}}  " + "  ".join(f"{c:>5}" for c in cols)]
    for name in names:
        lines.append(f"{name:<{width}}  " + "  ".join(_pct(scores[c]["iou"][name]) for c in cols))
    lines.append("-" * len(lines[0]))
    lines.append(f"{'mIoU':<{width}}  " + "  ".join(_pct(scores[c]["miou"]) for c in cols))
    lines.append(f"{'mIoU (fixed list)':<{width}}  " + "  ".join(_pct(scores[c].get("miou_fixed")) for c in cols))
    if regions:
        lines.append(f"{'mIoU (populated)':<{width}}  " + "  ".join(
            ["    -", *(_pct(scores[c]["miou_populated"]) for c in REGION_NAMES)]))
    lines.append(f"{'pixel accuracy':<{width}}  " + "  ".join(_pct(scores[c]["pixel_accuracy"]) for c in cols))
    if result.get("excluded"):
        lines.append(f"excluded from the mean (in neither ground truth nor prediction): "
                     f"{', '.join(result['excluded'])}")
    lines.append("mIoU: classes in the ground truth or the prediction (predicted but absent from the ground truth "
                 "scores 0); fixed list: the classes with ground-truth pixels (in each column's region)")
    stray = [f"{c}: {', '.join(scores[c]['stray'])}" for c in cols if scores[c].get("stray")]
    if stray:
        lines.append(f"stray (predicted, absent from the ground truth; not in the fixed list): {'; '.join(stray)}")
    return "\n".join(lines)

