"""THE one place where a dataset frame and a depth source become the segmenter's depth input.

Training (:mod:`depthseg.segmentation.dataset`), evaluation, prediction and the demo all call
:func:`depth_input`, so that they cannot disagree on hole filling, resampling order, intrinsics or encoding.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from depthseg.data.layout import DatasetLayout
from depthseg.encodings.encoding import DepthEncoding, encode, prepare
from depthseg.errors import DepthsegError
from depthseg.io.depth_png import read_depth_png

#: ``warp(depth [H, W] metres, K [3, 3]) -> (depth', K')``: a geometric transform (resize, crop, flip) applied
#: after hole filling and before encoding, with nearest resampling; K' describes the warped map.
Warp = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def frame_intrinsics(layout: DatasetLayout, frame_id: str, calib: dict | None = None) -> np.ndarray:
    """``[3, 3] float64`` K of a frame's left camera from ``calib/<id>.json`` (or its already read ``calib``)."""
    calib = layout.read_calib(frame_id) if calib is None else calib
    try:
        K = np.asarray(calib["K"], dtype=np.float64).reshape(3, 3)
    except (KeyError, TypeError, ValueError) as e:
        raise DepthsegError(f"{layout.calib(frame_id)}: needs K, a 3x3 matrix ({e})") from None
    return K


def read_source_depth(layout: DatasetLayout, source: str, frame_id: str) -> np.ndarray:
    """``[H, W] float32`` metres of ``depth/<source>/<id>.png``.

    Raises:
        DepthsegError: the map is missing (naming the file and the command that writes it) or unreadable.
    """
    path = layout.depth(source, frame_id)
    if not path.is_file():
        hint = f"depthseg depth --data {layout.root} --source {source}"
        if not path.parent.is_dir():
            raise DepthsegError(f"{path}: depth map not found: no source folder {source!r} in {layout.root / 'depth'} "
                                f"(write it with `{hint}`)")
        raise DepthsegError(f"{path}: depth map not found (write the missing maps with `{hint}`; for an option "
                            f"folder such as 'ipbasic-multiscale' give the options: see {path.parent / 'source.json'})")
    return read_depth_png(path)


def depth_input(layout: DatasetLayout | str | Path, frame_id: str, source: str,
                encoding: DepthEncoding | str = "hha", *, warp: Warp | None = None) -> np.ndarray:
    """The segmenter's depth input for one frame of a dataset.

    Steps, always in this order: read ``depth/<source>/<id>.png`` (metres) and the frame's K; fill the holes
    (:func:`depthseg.encodings.encoding.prepare`, IP-Basic unless ``encoding.fill == "none"``); apply ``warp``
    (the training augmentation's geometry, nearest resampling, with K updated); encode
    (:func:`depthseg.encodings.encoding.encode`).

    Args:
        layout: the dataset (a :class:`~depthseg.data.layout.DatasetLayout` or its folder).
        frame_id: e.g. ``"000002_10"``.
        source: depth source folder under ``depth/``, e.g. ``"sgbm"``, ``"ipbasic"``, ``"scadc"``.
        encoding: a :class:`~depthseg.encodings.encoding.DepthEncoding` or an encoding name with default
            constants (``"jet"``, ``"hha"``, ``"depth"``).
        warp: optional geometric transform, see :data:`Warp`.

    Returns:
        ``[C, H, W] float32`` (C = ``encoding.channels``), at the warped size.

    Raises:
        DepthsegError: missing map (the message names the file and the ``depthseg depth`` command that makes
            it), missing or bad calibration, a map whose size differs from the calibration's.
    """
    layout = layout if isinstance(layout, DatasetLayout) else DatasetLayout(layout)
    if isinstance(encoding, str):
        encoding = DepthEncoding(name=encoding)  # type: ignore[arg-type]
    depth = read_source_depth(layout, source, frame_id)
    calib = layout.read_calib(frame_id)
    K = frame_intrinsics(layout, frame_id, calib)
    size = calib.get("image_size")
    if size is not None and tuple(size) != (depth.shape[1], depth.shape[0]):
        raise DepthsegError(f"{layout.depth(source, frame_id)}: size {depth.shape[1]}x{depth.shape[0]} differs "
                            f"from the calibration's image_size {size[0]}x{size[1]}")
    filled = prepare(depth, encoding)
    if warp is not None:
        filled, K = warp(filled, K)
    return encode(filled, K, encoding)
