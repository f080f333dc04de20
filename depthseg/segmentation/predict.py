"""Predictions for new images (``depthseg predict``): train-id and palette PNGs, or a KITTI Semantics submission.

KITTI Semantics' server takes one PNG of Cityscapes label ids (uint8) per test image, named as the image
(``%06d_10.png``); train ids are mapped back with :func:`depthseg.io.labels.train_ids_to_label_ids`.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from tqdm import tqdm

from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_json, atomic_write_png
from depthseg.io.depth_png import read_depth_png
from depthseg.io.images import read_rgb
from depthseg.io.labels import colorize_train_ids, train_ids_to_label_ids
from depthseg.io.staging import StagedDir
from depthseg.segmentation.evaluate import PRED_COLOR_DIR, PRED_DIR
from depthseg.segmentation.inference import FramePredictor, no_depth_reason
from depthseg.segmentation.multiscale import Views

MARKER = "predict.json"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
KITTI_TEST_NAME = re.compile(r"^\d{6}_10$")


def find_images(folder: str | Path, kitti_names: bool = False) -> list[Path]:
    """The colour images of a folder, sorted by name.

    Raises:
        DepthsegError: no image, or (``kitti_names``) a name that is not a KITTI Semantics test name.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DepthsegError(f"{folder}: images folder not found")
    images = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    if not images:
        raise DepthsegError(f"{folder}: no image (*.png, *.jpg)")
    if kitti_names:
        bad = [p.name for p in images if not KITTI_TEST_NAME.match(p.stem)]
        if bad:
            raise DepthsegError(f"{folder / bad[0]}: a KITTI submission needs images named as KITTI Semantics' "
                                f"test images (%06d_10.png); {len(bad)} are not")
    return images


def read_intrinsics(calib: Path | None, name: str) -> np.ndarray | None:
    """``[3, 3]`` K of image ``name``: from ``calib/<name>.json`` (a folder as match-raw writes) or one JSON file
    for every image (key ``K``); None without ``calib``."""
    if calib is None:
        return None
    path = calib / f"{name}.json" if calib.is_dir() else calib
    try:
        return np.asarray(json.loads(path.read_text(encoding="utf-8"))["K"], np.float64).reshape(3, 3)
    except FileNotFoundError:
        raise DepthsegError(f"{path}: calibration not found") from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise DepthsegError(f"{path}: needs K, a 3x3 matrix ({e})") from None


def predict_images(segmenter: FramePredictor, images: Sequence[Path], out: str | Path, *, depth_dir: Path | None = None,
                   calib: Path | None = None, kitti_submission: bool = False, overwrite: bool = False,
                   checkpoint: Path | None = None, views: Views | None = None, batch: int = 1) -> int:
    """Segment ``images`` into ``out`` (published atomically). Returns the number of images.

    Args:
        depth_dir: depth PNGs named as the images (for a depth model): filled, then resized (nearest, K scaled
            alike) to each size the network sees and encoded there, as in training and ``evaluate-seg``.
        calib: K for the depth encoding (HHA needs it): a folder of ``<name>.json`` or one JSON file.
        views: test-time scales and flip (:mod:`depthseg.segmentation.multiscale`); default one view.
        batch: images a forward pass.
    """
    if segmenter.needs_completion_maps:
        raise DepthsegError(f"{checkpoint}: a stage-3 model (SCADC inside) reads stereo, lidar-completion and sparse "
                            f"lidar maps; score or save its predictions on a dataset with `depthseg evaluate-seg "
                            f"--checkpoint {checkpoint} --save-predictions`")
    if segmenter.needs_depth and depth_dir is None:
        raise DepthsegError(f"{checkpoint}: the model takes {segmenter.encoding_name} depth; pass --depth DIR")
    if not segmenter.needs_depth and depth_dir is not None:
        raise DepthsegError(f"{checkpoint}: {no_depth_reason(segmenter)}; --depth {depth_dir} would not be used")
    if segmenter.needs_depth and segmenter.encoding_name == "hha" and calib is None:
        raise DepthsegError(f"{checkpoint}: the model takes HHA depth, which needs the camera matrix; pass --calib")
    if batch < 1:
        raise DepthsegError(f"--batch {batch}: must be at least 1")
    views = views or Views()

    def frame(path: Path):
        rgb = read_rgb(path)
        depth = None
        if segmenter.needs_depth:
            depth_path = depth_dir / f"{path.stem}.png"
            metres = read_depth_png(depth_path)
            if metres.shape != rgb.shape[:2]:
                raise DepthsegError(f"{depth_path}: depth of size {metres.shape[1]}x{metres.shape[0]}, the "
                                    f"image is {rgb.shape[1]}x{rgb.shape[0]}")
            depth = segmenter.depth_at(metres, read_intrinsics(calib, path.stem))
        return segmenter.frame(rgb, depth)

    stage = StagedDir(out, overwrite, marker=MARKER, tool="predict")
    try:
        bar = tqdm(total=len(images), desc="predict", unit="image")
        for start in range(0, len(images), batch):
            chunk = images[start:start + batch]
            for path, pred in zip(chunk, segmenter.segment([frame(p) for p in chunk], views)):
                if kitti_submission:
                    atomic_write_png(stage.path / f"{path.stem}.png", train_ids_to_label_ids(pred))
                else:
                    atomic_write_png(stage.path / PRED_DIR / f"{path.stem}.png", pred)
                    atomic_write_png(stage.path / PRED_COLOR_DIR / f"{path.stem}.png",
                                     colorize_train_ids(pred)[..., ::-1].copy())
            bar.update(len(chunk))
        bar.close()
        atomic_write_json(stage.path / MARKER, {
            "kind": "depthseg predict", "checkpoint": None if checkpoint is None else str(Path(checkpoint).resolve()),
            "images": str(Path(images[0]).parent.resolve()), "depth": None if depth_dir is None else
            str(Path(depth_dir).resolve()), "encoding": segmenter.encoding_name,
            "format": "kitti-submission (label ids)" if kitti_submission else "train ids", **views.record(),
            "frames": [p.stem for p in images]})
        stage.publish()
    except BaseException:
        stage.discard()
        raise
    return len(images)
