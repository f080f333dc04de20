"""SCADC training and validation samples read from the dataset layout (:mod:`depthseg.data.layout`).

A sample (one dict, every map ``[1, h, w] float32`` unless said otherwise):

* ``stereo``: D_stereo, metres (0 = no estimate), from ``depth/<data.stereo>/<id>.png``;
* ``lidar``: D_lidar, metres, from ``depth/<data.lidar>/<id>.png``;
* ``sparse``: the raw projected lidar, metres, 0 = no return, from ``velodyne_raw/<id>.png``;
* ``target``: ground truth, metres, 0 = unknown, from ``groundtruth/`` or ``dense/`` (``data.target``);
* ``guide``: M_g of the (augmented) sparse mask, in [0, 1] (:func:`scadc.losses.guide_confidence`);
* ``upper``: ``[1, h, w] bool``, the upper scene (above each column's top lidar return,
  :mod:`depthseg.geometry.regions`), for validation by region.

Geometry, in this order: an optional resize of the whole frame to ``data.resize``; in training the released
augmentation (scale s in [scale_min, scale_max] with every depth divided by s, rotation within +-rotate_deg, crop,
horizontal flip); then the crop to ``data.crop`` (bottom-centre by default, bottom-left as released). Every map is
resampled with nearest neighbours (sparse maps must stay sparse; dense ones as well so that no depth is invented
across an edge); rotation fills with 0 (unknown). Random draws come from NumPy's global generator, which the
engine seeds per sample (:class:`depthseg.engine.seeding.SeededSamples`), so a sample's augmentation depends only
on the run's seed, the epoch and the sample index.

Leakage rule: the training frames are ``splits/<train_split>.txt`` minus every frame of a drive listed in
``splits/val_drives.txt`` when that file exists: the held-out drives, val and test (a depth network whose maps feed
an evaluation on this dataset's validation or test drives must never have trained on them). A frame's drive is its
calibration's ``source.drive``, or the ``<date>_drive_NNNN_sync`` part of its id.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Literal

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from depthseg.completion.inputs import DEFAULT_LIDAR, DEFAULT_STEREO
from depthseg.data.layout import DatasetLayout
from depthseg.errors import DepthsegError
from depthseg.geometry.regions import upper_scene_mask
from depthseg.io.depth_png import read_depth_png

_DRIVE_IN_ID = re.compile(r"(\d{4}_\d{2}_\d{2}_drive_\d{4}_sync)")
MAPS = ("stereo", "lidar", "sparse", "target")


@dataclasses.dataclass(frozen=True)
class ScadcDataConfig:
    """The ``data:`` section of a SCADC training config.

    Attributes:
        root: the dataset folder (a ``match-raw`` or ``import-dc`` output with ``depth/<stereo>``, ``depth/<lidar>``).
        stereo, lidar: folder names under ``depth/`` of the two input maps (:mod:`depthseg.completion.inputs`).
        target: ``groundtruth`` (KITTI Depth Completion, the released training) or ``dense`` (full-frame).
        train_split, val_split: split names (``splits/<name>.txt``); an empty val_split turns validation off.
        resize: ``[H, W]`` every frame is first resized to (nearest), ``[0, 0]`` = off.
        crop: ``[h, w]`` of a sample (multiples of 4; the frame, after resizing, must be at least this big).
        crop_anchor: ``bottom-centre`` (the usual KITTI crop) or ``bottom-left`` (the released code).
        scale_min, scale_max: the scale augmentation (depths divided by s); 1, 1 = off.
        rotate_deg: rotation within +-this many degrees (0 = off).
        flip: random horizontal flip.
        max_input_depth: metres; stereo and lidar input depths above it become 0 (unknown), 0 = keep all.
        max_target_depth: metres; target depths above it become 0 (not scored by the loss or the validation),
            0 = keep all. Far pixels dominate a loss in square metres (on the synthetic world the 6 % beyond 50 m
            outweigh the rest); KITTI Depth Completion's ground truth rarely exceeds 80 m.
        max_frames: use at most this many training frames (the first ones of the split), 0 = all.
    """

    root: str = "data/kitti_dc"
    stereo: str = DEFAULT_STEREO
    lidar: str = DEFAULT_LIDAR
    target: Literal["groundtruth", "dense"] = "groundtruth"
    train_split: str = "train"
    val_split: str = "val"
    resize: tuple[int, int] = (0, 0)
    crop: tuple[int, int] = (352, 1216)
    crop_anchor: Literal["bottom-centre", "bottom-left"] = "bottom-centre"
    scale_min: float = 1.0
    scale_max: float = 1.5
    rotate_deg: float = 5.0
    flip: bool = True
    max_input_depth: float = 0.0
    max_target_depth: float = 0.0
    max_frames: int = 0


def frame_drive(layout: DatasetLayout, frame_id: str) -> str | None:
    """The KITTI raw drive a frame comes from (calibration ``source.drive``, else from the id), or None."""
    try:
        drive = layout.recorded_drive(frame_id)
    except DepthsegError:
        drive = None
    if drive:
        return drive
    m = _DRIVE_IN_ID.search(frame_id)
    return m.group(1) if m else None


def training_frames(layout: DatasetLayout, split: str) -> tuple[list[str], int]:
    """The frames of ``split`` without those of the held-out (val and test) drives (the leakage rule of the module
    doc).

    Returns:
        (frame ids, how many were excluded).

    Raises:
        DepthsegError: ``splits/val_drives.txt`` exists and a frame's drive cannot be told.
    """
    ids = layout.read_split(split)
    path = layout.val_drives_file
    if not path.is_file():
        return ids, 0
    val_drives = set(layout.read_val_drives())
    kept = []
    for fid in ids:
        drive = frame_drive(layout, fid)
        if drive is None:
            raise DepthsegError(f"{layout.calib(fid)}: no source drive for frame {fid!r}, so the validation drives "
                                f"of {path} cannot be excluded")
        if drive not in val_drives:
            kept.append(fid)
    return kept, len(ids) - len(kept)


def _crop_box(h: int, w: int, ch: int, cw: int, anchor: str, path: str) -> tuple[int, int]:
    if h < ch or w < cw:
        raise DepthsegError(f"{path}: frame {w}x{h} is smaller than the crop {cw}x{ch} (data.crop)")
    left = 0 if anchor == "bottom-left" else (w - cw) // 2
    return h - ch, left


class ScadcFrames(Dataset):
    """SCADC samples of one split (see the module doc for the record and the augmentation).

    Args:
        cfg: the data section.
        split: which split; training splits follow the leakage rule.
        train: draw the augmentation (otherwise resize and crop only).
        guide_sigma: sigma of M_g, pixels.
        exclude_val_drives: apply the leakage rule (default: when ``train``).

    Raises:
        DepthsegError: a missing split, input map or sparse map (naming the file and the command that writes it),
            no frame with a target, or a crop that is not a multiple of 4.
    """

    def __init__(self, cfg: ScadcDataConfig, split: str, train: bool, guide_sigma: float = 0.6,
                 exclude_val_drives: bool | None = None) -> None:
        self.cfg, self.train, self.guide_sigma = cfg, train, guide_sigma
        self.layout = DatasetLayout(cfg.root)
        if cfg.crop[0] % 4 or cfg.crop[1] % 4 or min(cfg.crop) < 4:
            raise DepthsegError(f"data.crop {list(cfg.crop)}: both sides must be positive multiples of 4")
        if train if exclude_val_drives is None else exclude_val_drives:
            ids, self.excluded = training_frames(self.layout, split)
        else:
            ids, self.excluded = self.layout.read_split(split), 0
        with_target = [i for i in ids if self._path("target", i).is_file()]
        self.without_target = len(ids) - len(with_target)
        if not with_target:
            raise DepthsegError(f"{self.layout.root / cfg.target}: no {split} frame has a {cfg.target} map "
                                f"(data.target)")
        if train and cfg.max_frames:
            with_target = with_target[: cfg.max_frames]
        for fid in with_target:
            for key in ("stereo", "lidar", "sparse"):
                path = self._path(key, fid)
                if not path.is_file():
                    hint = (f"run depthseg depth --data {cfg.root} --source ..." if key != "sparse"
                            else "the dataset has no lidar map for it")
                    raise DepthsegError(f"{path}: missing ({hint})")
        self.ids = with_target

    def _path(self, key: str, fid: str):
        cfg, lay = self.cfg, self.layout
        if key == "stereo":
            return lay.depth(cfg.stereo, fid)
        if key == "lidar":
            return lay.depth(cfg.lidar, fid)
        if key == "sparse":
            return lay.velodyne_raw(fid)
        return lay.groundtruth(fid) if cfg.target == "groundtruth" else lay.dense(fid)

    def __len__(self) -> int:
        return len(self.ids)

    def read_maps(self, index: int) -> dict[str, np.ndarray]:
        """The frame's four maps, ``[H, W] float32`` metres, before any geometry."""
        fid = self.ids[index]
        maps = {key: read_depth_png(self._path(key, fid)).astype(np.float32) for key in MAPS}
        shapes = {m.shape for m in maps.values()}
        if len(shapes) != 1:
            raise DepthsegError(f"frame {fid}: maps of different sizes {sorted(shapes)}")
        if self.cfg.max_input_depth > 0:
            for key in ("stereo", "lidar"):
                maps[key][maps[key] > self.cfg.max_input_depth] = 0
        if self.cfg.max_target_depth > 0:
            maps["target"][maps["target"] > self.cfg.max_target_depth] = 0
        return maps

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        maps = self.read_maps(index)
        maps = self._geometry(maps, str(self.layout.root / self.ids[index]))
        out = {key: torch.from_numpy(np.ascontiguousarray(v))[None] for key, v in maps.items()}
        from scadc.losses import guide_confidence

        out["guide"] = guide_confidence(out["sparse"], self.guide_sigma)
        out["upper"] = torch.from_numpy(upper_scene_mask(maps["sparse"]))[None]
        return out

    def _geometry(self, maps: dict[str, np.ndarray], where: str) -> dict[str, np.ndarray]:
        import albumentations as A  # noqa: N812 (the albumentations convention)

        cfg = self.cfg
        near = dict(interpolation=cv2.INTER_NEAREST, mask_interpolation=cv2.INTER_NEAREST)
        ops = []
        H, W = next(iter(maps.values())).shape
        if cfg.resize[0] and cfg.resize[1] and (H, W) != tuple(cfg.resize):
            ops.append(A.Resize(cfg.resize[0], cfg.resize[1], **near))
            H, W = cfg.resize
        scale, flip = 1.0, False
        if self.train:
            scale = float(np.random.uniform(cfg.scale_min, cfg.scale_max))
            angle = float(np.random.uniform(-cfg.rotate_deg, cfg.rotate_deg)) if cfg.rotate_deg else 0.0
            flip = bool(cfg.flip and np.random.uniform() < 0.5)
            if angle:
                ops.append(A.Rotate(limit=(angle, angle), border_mode=cv2.BORDER_CONSTANT, fill=0, fill_mask=0,
                                    p=1.0, **near))
            if scale != 1.0:
                H, W = int(round(H * scale)), int(round(W * scale))
                ops.append(A.Resize(H, W, **near))
        top, left = _crop_box(H, W, cfg.crop[0], cfg.crop[1], cfg.crop_anchor, where)
        if (H, W) != tuple(cfg.crop):
            ops.append(A.Crop(left, top, left + cfg.crop[1], top + cfg.crop[0]))
        if flip:
            ops.append(A.HorizontalFlip(p=1.0))
        if ops:
            res = A.Compose(ops)(image=maps["target"], masks=[maps[k] for k in MAPS[:3]])
            maps = dict(zip(MAPS[:3], res["masks"]), target=res["image"])
        if scale != 1.0:
            maps = {k: v / np.float32(scale) for k, v in maps.items()}
        return maps
