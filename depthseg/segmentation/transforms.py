"""The joint augmentation of a segmentation sample (albumentations): image, label and depth move together.

Geometry (train): a random scale (``resize`` times a factor drawn from ``scale``), a crop of ``crop`` pixels
(padded where the scaled image is smaller: label 255, depth 0 = unknown, image 0), a horizontal flip with
probability 1/2. Photometric changes (brightness, contrast, saturation, hue) touch the RGB image only.
Labels and depth are resampled with nearest neighbours (depth before it is encoded: averaging two depths across
an object edge invents a surface that is on neither). Validation: the ``resize`` only, then a centre pad/crop
to ``val_size`` (so validation batches stack), or no pad/crop with ``val_size`` ``[0, 0]``.

The intrinsics follow the geometry (HHA needs the K of the warped map): two keypoints, the principal point and
a point 100 px right of and below it, go through the same pipeline, and the new K is read from where they land
(a flip mirrors the camera: the principal point flips, the focal lengths stay positive).

Randomness: each call draws the pipeline's seed from NumPy's global generator, which the training engine seeds
per sample (:class:`depthseg.engine.seeding.SeededSamples`), so a sample's augmentation depends only on
(run seed, epoch, index): not on workers, world size or resumption.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import albumentations as A  # noqa: N812 (the albumentations convention)
import cv2
import numpy as np

IGNORE = 255
_KP_OFFSET = 100.0
#: the float maps a sample may carry, all moved with nearest resampling (``depth``: the map to encode; the others:
#: stage 3's raw SCADC inputs and depth target, metres, 0 = unknown)
MAP_KEYS = ("depth", "stereo", "lidar", "sparse", "depth_gt")


@dataclasses.dataclass(frozen=True)
class AugmentConfig:
    """The augmentation part of a segmentation config's ``data:`` section.

    Attributes:
        resize: scale applied to every sample, train and validation (e.g. 1/3 for fast CPU presets).
        scale: ``[min, max]`` random scale factor on top of ``resize`` (training).
        crop: ``[height, width]`` of training crops.
        flip: random horizontal flips (training).
        photometric: random brightness, contrast, saturation and hue on RGB (training).
        val_size: ``[height, width]`` validation samples are centre-padded/cropped to; ``[0, 0]`` keeps the size.
    """

    resize: float = 1.0
    scale: tuple[float, float] = (0.75, 1.25)
    crop: tuple[int, int] = (384, 1248)
    flip: bool = True
    photometric: bool = True
    val_size: tuple[int, int] = (384, 1248)

    def __post_init__(self) -> None:
        if self.resize <= 0 or not 0 < self.scale[0] <= self.scale[1]:
            raise ValueError(f"data.resize must be > 0 and data.scale 0 < min <= max, got {self.resize}, {self.scale}")
        if min(self.crop) <= 0:
            raise ValueError(f"data.crop must be positive, got {list(self.crop)}")
        if min(self.val_size) < 0 or (0 in self.val_size and max(self.val_size) > 0):
            raise ValueError(f"data.val_size must be positive or [0, 0], got {list(self.val_size)}")


class JointTransform:
    """Applies one draw of the pipeline to ``image`` (uint8 RGB), ``label`` (uint8 train ids) and ``depth``.

    Args:
        cfg: the augmentation settings. train: training augmentation (else the deterministic validation one).
    """

    def __init__(self, cfg: AugmentConfig, train: bool) -> None:
        self.cfg, self.train = cfg, train
        lo, hi = (cfg.resize * cfg.scale[0], cfg.resize * cfg.scale[1]) if train else (cfg.resize, cfg.resize)
        ops: list[Any] = []
        if (lo, hi) != (1.0, 1.0):
            ops.append(A.RandomScale(scale_limit=(lo - 1.0, hi - 1.0), interpolation=cv2.INTER_LINEAR,
                                     mask_interpolation=cv2.INTER_NEAREST, p=1.0))
        size = cfg.crop if train else cfg.val_size
        if min(size) > 0:
            h, w = size
            ops.append(A.PadIfNeeded(min_height=h, min_width=w, position="center", border_mode=cv2.BORDER_CONSTANT,
                                     fill=0, fill_mask=0))
            ops.append(A.RandomCrop(h, w) if train else A.CenterCrop(h, w))
        if train and cfg.flip:
            ops.append(A.HorizontalFlip(p=0.5))
        if train and cfg.photometric:
            ops.append(A.ColorJitter(brightness=0.25, contrast=0.25, saturation=0.25, hue=0.02, p=0.8))
        self.identity = not ops
        self.pipeline = None if self.identity else A.Compose(
            ops, additional_targets=dict.fromkeys(MAP_KEYS, "mask"), mask_interpolation=cv2.INTER_NEAREST,
            keypoint_params=A.KeypointParams(format="xy", remove_invisible=False), seed=0)

    def __call__(self, image: np.ndarray | None, label: np.ndarray, depth: np.ndarray | None = None,
                 K: np.ndarray | None = None, maps: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """Transform one sample.

        Args:
            image: ``[H, W, 3] uint8`` or None (a depth-only model). label: ``[H, W] uint8`` train ids, 255 ignore.
            depth: ``[H, W] float32`` metres (hole-filled), or None. K: ``[3, 3]`` intrinsics, or None.
            maps: more ``[H, W] float32`` maps by name (:data:`MAP_KEYS`), moved like ``depth``.

        Returns:
            the same keys (``image``, ``label``, ``depth``, ``K`` and the ``maps`` names) transformed; absent
            inputs stay absent.
        """
        maps = dict(maps or {})
        if depth is not None:
            maps["depth"] = depth
        unknown = set(maps) - set(MAP_KEYS)
        if unknown:
            raise ValueError(f"unknown map names {sorted(unknown)}; valid: {', '.join(MAP_KEYS)}")
        if self.pipeline is None:  # validation at the stored size
            out = {"label": label, "image": image, "K": None if K is None else np.array(K, float), **maps}
            return {k: v for k, v in out.items() if v is not None}
        self.pipeline.set_random_seed(int(np.random.randint(0, 2**31 - 1)))
        # pads write 0 into every mask: shift the label by one so that a pad becomes 255 (ignore) again
        shifted = (label.astype(np.uint16) + 1).astype(np.uint8)
        data: dict[str, Any] = {"mask": shifted}
        data["image"] = image if image is not None else np.zeros((*label.shape, 3), np.uint8)
        for name, m in maps.items():
            data[name] = np.asarray(m, np.float32)
        if K is not None:
            data["keypoints"] = np.array([[K[0, 2], K[1, 2]], [K[0, 2] + _KP_OFFSET, K[1, 2] + _KP_OFFSET]])
        else:
            data["keypoints"] = np.zeros((0, 2))
        out = self.pipeline(**data)
        result: dict[str, np.ndarray] = {"label": (out["mask"].astype(np.int16) - 1).astype(np.uint8)}
        if image is not None:
            result["image"] = out["image"]
        for name in maps:
            result[name] = out[name]
        if K is not None:
            kp = np.asarray(out["keypoints"], np.float64)
            K2 = np.array(K, np.float64, copy=True)
            K2[0, 0] = K[0, 0] * abs(kp[1, 0] - kp[0, 0]) / _KP_OFFSET
            K2[1, 1] = K[1, 1] * abs(kp[1, 1] - kp[0, 1]) / _KP_OFFSET
            K2[0, 2], K2[1, 2] = kp[0, 0], kp[0, 1]
            result["K"] = K2
        return result
