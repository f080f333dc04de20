"""Segmentation samples from the dataset layout (``image_2/``, ``semantic/``, ``depth/<source>/``, ``calib/``).

A sample is a dict of tensors with fixed keys:

* ``rgb``: ``[3, H, W] float32``, ImageNet-normalised (:func:`depthseg.encodings.normalise_rgb`), when the model
  reads RGB;
* ``depth``: ``[C, H, W] float32``, the encoded depth of the named source from
  :func:`depthseg.encodings.depth_input` (C = 3 for jet/hha, 1 for depth), when the model reads depth;
* ``label``: ``[H, W] int64`` train ids 0..18, 255 = ignore;
* ``index``: ``int64`` scalar, the position of the frame in :attr:`SegmentationDataset.frame_ids`;
* with ``raw_maps`` (stage 3, SCADC inside the network): ``stereo``, ``lidar``, ``sparse``, ``depth_gt``, each
  ``[1, H, W] float32`` metres (0 = unknown), resampled with the same geometry, not encoded.

Every file a sample needs is checked when the dataset is built, so a run fails at its start, naming the
missing file and the command that makes it, not an hour in.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch.utils.data import Dataset

from depthseg.data.layout import DatasetLayout
from depthseg.encodings import DepthEncoding, depth_input, frame_intrinsics, normalise_rgb
from depthseg.errors import DepthsegError, KittiFormatError
from depthseg.io.depth_png import read_depth_png
from depthseg.io.images import read_png_unchanged, read_rgb
from depthseg.segmentation.transforms import IGNORE, AugmentConfig, JointTransform

Modality = Literal["rgb", "depth", "rgbd"]
MODALITIES = ("rgb", "depth", "rgbd")
NUM_CLASSES = 19


def raw_map_path(layout: DatasetLayout, spec: str, frame_id: str) -> Path:
    """The file of a raw map: ``spec`` is ``velodyne_raw``, ``groundtruth``, ``dense`` or ``depth/<source>``."""
    if spec.startswith("depth/"):
        return layout.depth(spec[len("depth/"):], frame_id)
    if spec in ("velodyne_raw", "groundtruth", "dense"):
        return getattr(layout, spec)(frame_id)
    raise DepthsegError(f"raw map {spec!r}: expected velodyne_raw, groundtruth, dense or depth/<source>")


def raw_map_hint(layout: DatasetLayout, spec: str) -> str:
    """The command that writes a missing raw map (for its error message)."""
    if spec.startswith("depth/"):
        return f"write it with `depthseg depth --data {layout.root} --source {spec[len('depth/'):]}`"
    return {"velodyne_raw": "written by `depthseg match-raw`",
            "groundtruth": "written by `depthseg match-raw --depth-annotated DIR`",
            "dense": "written by `depthseg match-raw --dense-depth DIR` (the synthetic world has it)"}[spec]


def read_train_ids(path: str | Path) -> np.ndarray:
    """``[H, W] uint8`` train ids (0..18, 255 = ignore) of a dataset's ``semantic/<id>.png``.

    Raises:
        KittiFormatError: not a one-channel uint8 PNG, or values other than 0..18 and 255.
    """
    ids = read_png_unchanged(path)
    if ids.dtype != np.uint8 or ids.ndim != 2:
        raise KittiFormatError(path, f"train-id label PNG must be one-channel uint8, got {ids.dtype} {ids.shape}")
    bad = np.setdiff1d(np.unique(ids), np.r_[np.arange(NUM_CLASSES), IGNORE])
    if bad.size:
        raise KittiFormatError(path, f"values {bad[:5].tolist()} are not train ids (0..18, 255 = ignore); "
                                     "semantic/ holds train ids, not Cityscapes label ids")
    return ids


class SegmentationDataset(Dataset):
    """Frames of one split of a dataset as segmentation samples (see the module doc for the keys).

    Args:
        root: the dataset folder (``match-raw`` or ``import-cityscapes`` output).
        split: ``train`` or ``val`` (a ``splits/<split>.txt``), or an explicit list of frame ids.
        modality: what the model reads: ``rgb``, ``depth`` or ``rgbd``.
        depth_source: folder under ``depth/`` (needed for ``depth`` and ``rgbd``).
        encoding: the depth encoding (needed for ``depth`` and ``rgbd``).
        augment: the augmentation settings; ``train`` picks the random (training) or the deterministic
            (validation) pipeline.
        raw_maps: sample key (``stereo``, ``lidar``, ``sparse``, ``depth_gt``) -> map (``velodyne_raw``,
            ``groundtruth``, ``dense`` or ``depth/<source>``), read as metres and resampled, not encoded.
        optional_maps: keys of ``raw_maps`` that may be missing for a frame (all 0 then, e.g. a depth target).

    Raises:
        DepthsegError: a missing split, image, label, calibration or depth map (naming the file and the
            command that writes it), or a bad modality.
    """

    def __init__(self, root: str | Path, split: str | Sequence[str], modality: Modality = "rgb",
                 depth_source: str = "", encoding: DepthEncoding | None = None,
                 augment: AugmentConfig | None = None, train: bool = False,
                 raw_maps: dict[str, str] | None = None, optional_maps: Sequence[str] = ()) -> None:
        if modality not in MODALITIES:
            raise DepthsegError(f"modality must be one of {', '.join(MODALITIES)}, got {modality!r}")
        self.layout = DatasetLayout(root)
        self.frame_ids = list(self.layout.read_split(split) if isinstance(split, str) else split)
        self.modality = modality
        self.uses_rgb = modality in ("rgb", "rgbd")
        self.uses_depth = modality in ("depth", "rgbd")
        if self.uses_depth and not depth_source:
            raise DepthsegError(f"modality {modality!r} needs a depth source (data.depth_source, e.g. sgbm)")
        self.depth_source = depth_source
        self.encoding = encoding or DepthEncoding()
        self.transform = JointTransform(augment or AugmentConfig(val_size=(0, 0)), train=train)
        self.raw_maps = dict(raw_maps or {})
        self.optional_maps = set(optional_maps)
        for spec in self.raw_maps.values():
            raw_map_path(self.layout, spec, "x")  # a bad spec fails here
        self._check_files()

    def _check_files(self) -> None:
        made_by = "written by `depthseg match-raw` (or `depthseg import-cityscapes`)"
        for frame_id in self.frame_ids:
            label = self.layout.semantic(frame_id)
            if not label.is_file():
                raise DepthsegError(f"{label}: label not found ({made_by})")
            if self.uses_rgb and not self.layout.image_2(frame_id).is_file():
                raise DepthsegError(f"{self.layout.image_2(frame_id)}: image not found ({made_by})")
            if self.uses_depth:
                if not self.layout.calib(frame_id).is_file():
                    raise DepthsegError(f"{self.layout.calib(frame_id)}: calibration not found ({made_by})")
                path = self.layout.depth(self.depth_source, frame_id)
                if not path.is_file():
                    raise DepthsegError(f"{path}: depth map not found (write it with `depthseg depth --data "
                                        f"{self.layout.root} --source {self.depth_source}`)")
            for key, spec in self.raw_maps.items():
                path = raw_map_path(self.layout, spec, frame_id)
                if key not in self.optional_maps and not path.is_file():
                    raise DepthsegError(f"{path}: {key} map not found ({raw_map_hint(self.layout, spec)})")

    def __len__(self) -> int:
        return len(self.frame_ids)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        frame_id = self.frame_ids[index]
        label = read_train_ids(self.layout.semantic(frame_id))
        rgb = read_rgb(self.layout.image_2(frame_id)) if self.uses_rgb else None
        if rgb is not None and rgb.shape[:2] != label.shape:
            raise DepthsegError(f"{self.layout.image_2(frame_id)}: size {rgb.shape[1]}x{rgb.shape[0]} differs from "
                                f"the label's {label.shape[1]}x{label.shape[0]}")
        sample: dict[str, torch.Tensor] = {}
        raw = {}
        for key, spec in self.raw_maps.items():
            path = raw_map_path(self.layout, spec, frame_id)
            raw[key] = read_depth_png(path) if path.is_file() else np.zeros(label.shape, np.float32)
            if raw[key].shape != label.shape:
                raise DepthsegError(f"{path}: size {raw[key].shape[1]}x{raw[key].shape[0]} differs from the label's "
                                    f"{label.shape[1]}x{label.shape[0]}")
        if self.uses_depth:
            seen: dict[str, np.ndarray] = {}

            def warp(depth: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                if depth.shape != label.shape:
                    raise DepthsegError(f"{self.layout.depth(self.depth_source, frame_id)}: size {depth.shape[1]}x"
                                        f"{depth.shape[0]} differs from the label's {label.shape[1]}x{label.shape[0]}")
                out = self.transform(rgb, label, depth, K, maps=raw)  # one draw moves image, label and maps
                seen.update(out)
                return out["depth"], out["K"]

            sample["depth"] = torch.from_numpy(depth_input(self.layout, frame_id, self.depth_source, self.encoding,
                                                           warp=warp))
            out = seen
        else:
            out = self.transform(rgb, label, maps=raw)
        if rgb is not None:
            sample["rgb"] = torch.from_numpy(normalise_rgb(out["image"]))
        for key in raw:
            sample[key] = torch.from_numpy(np.ascontiguousarray(out[key], dtype=np.float32))[None]
        sample["label"] = torch.from_numpy(out["label"].astype(np.int64))
        sample["index"] = torch.tensor(index, dtype=torch.int64)
        return sample

    def intrinsics(self, index: int) -> np.ndarray:
        """``[3, 3]`` K of a frame as stored (before augmentation)."""
        return frame_intrinsics(self.layout, self.frame_ids[index])
