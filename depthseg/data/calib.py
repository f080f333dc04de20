"""A dataset frame's calibration, ``OUT/calib/<id>.json``, as one typed record.

The tools that write a dataset (``match-raw``, ``import-dc``) write it with :func:`calib_record`; everything that
reads it goes through :meth:`depthseg.data.layout.DatasetLayout.read_calib`, which returns a :class:`FrameCalib`.
Only ``K``, ``baseline`` and ``image_size`` are required, so a hand-made dataset stays readable; the projection
matrices and the source are there when the dataset's tool wrote them.

JSON keys: ``K`` (3x3), ``baseline`` (metres), ``image_size`` ([width, height]), optional ``P2``, ``P3`` (3x4),
``R_rect`` (3x3), ``velo_to_cam`` (4x4) and ``source`` (``date``, ``drive``, ``frame`` and further provenance).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from depthseg.errors import DepthsegError
from depthseg.io.calibration import CameraCalib


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class FrameSource:
    """Where a frame came from: KITTI raw ``date``, ``drive`` (``<date>_drive_NNNN_sync``) and 10-digit ``frame``,
    and further provenance (``calib_dir``, ``velodyne``, ...) in ``details``. Fields unknown to the writer are
    None."""

    date: str | None = None
    drive: str | None = None
    frame: str | None = None
    details: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"date": self.date, "drive": self.drive, "frame": self.frame, **self.details}


@dataclass(frozen=True, eq=False)
class FrameCalib:
    """The calibration of one dataset frame (read-only arrays).

    Attributes:
        K: ``[3, 3] float64`` intrinsics of the left colour camera (image_2), pixels.
        baseline: stereo baseline between image_2 and image_3, metres (about 0.54 on KITTI).
        image_size: ``(width, height)`` of every map of the frame, pixels.
        P2, P3: ``[3, 4]`` projections of rectified camera-0 coordinates into image_2 / image_3, or None.
        R_rect: ``[3, 3]`` rectifying rotation ``R_rect_00``, or None.
        velo_to_cam: ``[4, 4]`` Velodyne -> unrectified camera 0, metres, or None.
        source: provenance, or None.
        path: the file it was read from ("" when built in memory).
    """

    K: np.ndarray
    baseline: float
    image_size: tuple[int, int]
    P2: np.ndarray | None = None
    P3: np.ndarray | None = None
    R_rect: np.ndarray | None = None
    velo_to_cam: np.ndarray | None = None
    source: FrameSource | None = None
    path: str = ""

    @property
    def focal(self) -> float:
        """Horizontal focal length of the left camera, pixels."""
        return float(self.K[0, 0])

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the frame's maps."""
        return self.image_size[1], self.image_size[0]

    def crop(self, left: int, top: int, width: int, height: int) -> FrameCalib:
        """The calibration of the crop ``[top:top + height, left:left + width]``: the principal point (and the
        projections' image origin) moves by ``(-left, -top)``; the baseline is unchanged."""
        if left < 0 or top < 0 or width < 1 or height < 1 or left + width > self.image_size[0] \
                or top + height > self.image_size[1]:
            raise ValueError(f"crop {width}x{height} at ({left}, {top}) is not inside {self.image_size}")
        shift = np.array([[1.0, 0.0, -left], [0.0, 1.0, -top], [0.0, 0.0, 1.0]])
        return replace(self, K=_frozen(shift @ self.K), image_size=(width, height),
                       P2=None if self.P2 is None else _frozen(shift @ self.P2),
                       P3=None if self.P3 is None else _frozen(shift @ self.P3))

    def to_dict(self) -> dict[str, Any]:
        """The JSON record (see the module doc)."""
        out: dict[str, Any] = {"K": self.K.tolist()}
        for key in ("P2", "P3", "R_rect", "velo_to_cam"):
            value = getattr(self, key)
            if value is not None:
                out[key] = value.tolist()
        out["baseline"] = self.baseline
        out["image_size"] = list(self.image_size)
        if self.source is not None:
            out["source"] = self.source.to_dict()
        return out

    def __getitem__(self, key: str) -> Any:
        """``calib["K"]`` and the like: the JSON record's values, for code written against the plain dict."""
        return self.to_dict()[key]

    @classmethod
    def from_camera(cls, calib: CameraCalib, image_size: tuple[int, int],
                    source: FrameSource | None = None) -> FrameCalib:
        """The record of a frame of ``image_size`` taken with a KITTI raw (or object-benchmark) calibration."""
        return cls(K=_frozen(calib.K), baseline=calib.baseline, image_size=(int(image_size[0]), int(image_size[1])),
                   P2=_frozen(calib.P2), P3=_frozen(calib.P3), R_rect=_frozen(calib.R_rect),
                   velo_to_cam=_frozen(calib.velo_to_cam), source=source)

    @classmethod
    def from_dict(cls, record: Any, path: str | Path = "<calib>") -> FrameCalib:
        """Parse and check a JSON record.

        Raises:
            DepthsegError: naming ``path`` and the key that is missing or malformed.
        """
        if not isinstance(record, dict):
            raise DepthsegError(f"{path}: calibration record is not a JSON object")

        def matrix(key: str, shape: tuple[int, int], required: bool) -> np.ndarray | None:
            if key not in record or record[key] is None:
                if required:
                    raise DepthsegError(f"{path}: calibration needs {key!r} (have: {', '.join(record) or 'none'})")
                return None
            try:
                a = np.asarray(record[key], dtype=np.float64)
            except (TypeError, ValueError):
                a = None
            if a is None or a.size != shape[0] * shape[1] or not np.isfinite(a).all():
                raise DepthsegError(f"{path}: calibration {key!r} must be {shape[0]}x{shape[1]} finite numbers")
            return _frozen(a.reshape(shape))

        K = matrix("K", (3, 3), True)
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise DepthsegError(f"{path}: calibration 'K' has a focal length that is not positive")
        try:
            baseline = float(record["baseline"])
        except KeyError:
            raise DepthsegError(f"{path}: calibration needs 'baseline'") from None
        except (TypeError, ValueError):
            raise DepthsegError(f"{path}: calibration 'baseline' is not a number") from None
        if not np.isfinite(baseline) or baseline <= 0:
            raise DepthsegError(f"{path}: calibration 'baseline' {baseline} is not a positive length")
        size = record.get("image_size")
        if (not isinstance(size, (list, tuple)) or len(size) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 and float(v).is_integer()
                           for v in size)):
            raise DepthsegError(f"{path}: calibration 'image_size' must be [width, height] in whole pixels, "
                                f"got {size!r}")
        src = record.get("source")
        source = None
        if isinstance(src, dict):
            known = ("date", "drive", "frame")
            source = FrameSource(*(None if src.get(k) is None else str(src[k]) for k in known),
                                 details=MappingProxyType({k: v for k, v in src.items() if k not in known}))
        return cls(K=K, baseline=baseline, image_size=(int(size[0]), int(size[1])), P2=matrix("P2", (3, 4), False),
                   P3=matrix("P3", (3, 4), False), R_rect=matrix("R_rect", (3, 3), False),
                   velo_to_cam=matrix("velo_to_cam", (4, 4), False), source=source, path=str(path))
