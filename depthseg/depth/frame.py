"""The frame record a depth source reads: images, sparse lidar, intrinsics and other sources' maps."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from depthseg.data.layout import DatasetLayout
from depthseg.errors import DepthsegError, require_file
from depthseg.io.depth_png import read_depth_png
from depthseg.io.images import read_rgb


@dataclass(frozen=True, eq=False)
class Frame:
    """One frame of a :class:`~depthseg.data.layout.DatasetLayout`, as the depth sources see it.

    Attributes:
        frame_id: the dataset id, e.g. ``"000002_10"``.
        rgb_left: ``[H, W, 3] uint8`` RGB of the left colour camera (image_2).
        rgb_right: ``[H, W, 3] uint8`` RGB of the right colour camera (image_3), None when the dataset has none.
        sparse_depth: ``[H, W] float32`` projected lidar of the left camera, metres, 0 = no return; None when
            the dataset has none.
        K: ``[3, 3] float64`` intrinsics of the left camera, pixels.
        baseline: stereo baseline between the two colour cameras, metres (about 0.54 on KITTI).
        image_size: ``(width, height)`` in pixels.
        inputs: depth maps of other sources this frame was loaded with, by source (folder) name,
            each ``[H, W] float32`` metres, 0 = unknown. Sources that declare ``requires`` read them here.
    """

    frame_id: str
    rgb_left: np.ndarray
    rgb_right: np.ndarray | None
    sparse_depth: np.ndarray | None
    K: np.ndarray
    baseline: float
    image_size: tuple[int, int]
    inputs: Mapping[str, np.ndarray] = field(default_factory=dict)

    @property
    def focal(self) -> float:
        """Horizontal focal length of the left camera, pixels."""
        return float(self.K[0, 0])

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of every map of the frame."""
        return self.image_size[1], self.image_size[0]

    def check_map(self, path: Path, depth: np.ndarray) -> np.ndarray:
        """``depth`` (read from ``path``) if it has the frame's size; otherwise a one-line error naming the file."""
        if depth.shape != self.shape:
            raise DepthsegError(f"{path}: size {depth.shape[1]}x{depth.shape[0]} differs from frame "
                                f"{self.frame_id}'s {self.image_size[0]}x{self.image_size[1]}")
        return depth


def _check_size(path: Path, array: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    if (array.shape[1], array.shape[0]) != size:
        raise DepthsegError(f"{path}: size {array.shape[1]}x{array.shape[0]} differs from the calibration's "
                            f"image_size {size[0]}x{size[1]}")
    return array


def load_frame(layout: DatasetLayout, frame_id: str, inputs: Iterable[str] = (), right: bool = True,
               lidar: bool = True) -> Frame:
    """Load a frame from the dataset layout.

    Args:
        layout: the dataset.
        frame_id: which frame.
        inputs: names of depth sources whose maps ``OUT/depth/<name>/<id>.png`` are loaded into
            :attr:`Frame.inputs` (they must exist).
        right, lidar: load the right image and the sparse lidar map (when they exist); a source that does not
            read them need not pay for them, nor fail on a broken one.

    Raises:
        DepthsegError: the left image or calibration is missing or unreadable, a map's size differs from the
            calibration, or a requested input map is missing (the message names the file).
    """
    calib = layout.read_calib(frame_id)
    K, baseline, size = calib.K.copy(), calib.baseline, calib.image_size
    left = _check_size(layout.image_2(frame_id), read_rgb(layout.image_2(frame_id)), size)
    right_path = layout.image_3(frame_id)
    rgb_right = _check_size(right_path, read_rgb(right_path), size) if right and right_path.is_file() else None
    lidar_path = layout.velodyne_raw(frame_id)
    sparse = _check_size(lidar_path, read_depth_png(lidar_path), size) if lidar and lidar_path.is_file() else None
    maps = {}
    for name in inputs:
        path = require_file(layout.depth(name, frame_id), f"input depth map of source {name!r}",
                            hint=f"run `depthseg depth --source {name}` first")
        maps[name] = _check_size(path, read_depth_png(path), size)
    return Frame(frame_id=frame_id, rgb_left=left, rgb_right=rgb_right, sparse_depth=sparse, K=K,
                 baseline=baseline, image_size=size, inputs=maps)
