"""The depth encoding a segmenter is trained with (the ``depth:`` config section) and the network input it gives.

Network input of each encoding, ``[C, H, W] float32``:

* ``jet``: the 3-channel JET image (:mod:`depthseg.encodings.jet`) in 0..1, normalised with ImageNet's mean
  and standard deviation like the RGB input (the depth expert starts from the same ImageNet weights);
* ``hha``: the 3-channel HHA image (:mod:`depthseg.encodings.hha`) in 0..1, normalised the same way;
* ``depth``: one channel, ``metres / depth_scale`` (:mod:`depthseg.encodings.raw`).

Holes are filled first (:mod:`depthseg.encodings.fill`, IP-Basic by default); :meth:`DepthEncoding.describe`
says so, and the encoding is part of every checkpoint's config, so a model is always fed as it was trained.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from depthseg.encodings.fill import FILL_METHODS, fill_holes
from depthseg.encodings.hha import GRAVITY_MODES, GROUND_MODES, HHA_DRIVING, HHAParams, hha
from depthseg.encodings.jet import JET_FAR_M, JET_MODES, JET_NEAR_M, jet, jet_torch
from depthseg.encodings.raw import DEPTH_SCALE_M, scaled_depth

ENCODINGS = ("jet", "hha", "depth")
#: ImageNet statistics (torchvision's), applied to the RGB image and to the 3-channel depth encodings.
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclasses.dataclass(frozen=True)
class DepthEncoding:
    """How a depth map becomes the network's depth input (the ``depth:`` section of a segmentation config).

    Attributes:
        name: ``jet``, ``hha`` or ``depth``.
        fill: ``ipbasic`` (fill holes first, as the SSMA authors did) or ``none``.
        jet_mode: ``inverse`` (normalised inverse depth, near = red, the SSMA Cityscapes look) or ``depth``.
        jet_near, jet_far: metres at the two ends of the JET range.
        hha_ground: ``camera`` (``hha_camera_height`` below the camera), ``estimate`` (robust) or ``minimum``
            (the reference rule). hha_camera_height: metres (KITTI 1.65). hha_gravity: ``estimate`` or ``camera``.
        depth_scale: metres per unit of the ``depth`` input.
    """

    name: Literal["jet", "hha", "depth"] = "hha"
    fill: Literal["ipbasic", "none"] = "ipbasic"
    jet_mode: Literal["inverse", "depth"] = "inverse"
    jet_near: float = JET_NEAR_M
    jet_far: float = JET_FAR_M
    hha_ground: Literal["camera", "estimate", "minimum"] = "camera"
    hha_camera_height: float = 1.65
    hha_gravity: Literal["estimate", "camera"] = "estimate"
    depth_scale: float = DEPTH_SCALE_M

    def __post_init__(self) -> None:
        for key, value, valid in (("name", self.name, ENCODINGS), ("fill", self.fill, FILL_METHODS),
                                  ("jet_mode", self.jet_mode, JET_MODES), ("hha_ground", self.hha_ground, GROUND_MODES),
                                  ("hha_gravity", self.hha_gravity, GRAVITY_MODES)):
            if value not in valid:
                raise ValueError(f"depth.{key}: expected one of {', '.join(valid)}, got {value!r}")
        if not 0 < self.jet_near < self.jet_far:
            raise ValueError(f"depth.jet_near/jet_far: need 0 < near < far, got {self.jet_near}, {self.jet_far}")
        if self.depth_scale <= 0 or self.hha_camera_height <= 0:
            raise ValueError("depth.depth_scale and depth.hha_camera_height must be > 0")

    @property
    def channels(self) -> int:
        """Channels of the network input: 3 (jet, hha) or 1 (depth)."""
        return 1 if self.name == "depth" else 3

    @property
    def hha_params(self) -> HHAParams:
        """The HHA constants: :data:`~depthseg.encodings.hha.HHA_DRIVING` with this section's ground and gravity."""
        return dataclasses.replace(HHA_DRIVING, ground=self.hha_ground, camera_height=self.hha_camera_height,
                                   gravity=self.hha_gravity)

    @property
    def differentiable(self) -> bool:
        """Whether :func:`encode_torch` can compute it inside a network (jet, depth; HHA cannot)."""
        return self.name != "hha"

    def describe(self) -> str:
        """One line: the encoding, its constants and the hole filling."""
        if self.name == "jet":
            what = f"jet of normalised {'inverse depth' if self.jet_mode == 'inverse' else 'depth'}, " \
                   f"{self.jet_near:g}..{self.jet_far:g} m"
        elif self.name == "hha":
            p = self.hha_params
            what = (f"hha (driving constants: R = {p.disparity_scale:g} / max(Z, {p.min_depth:g} m), "
                    f"G in {p.height_unit * 100:g} cm steps, B = angle + {p.angle_offset:g}; ground {p.ground}"
                    f"{f' {p.camera_height:g} m' if p.ground == 'camera' else ''}, gravity {p.gravity})")
        else:
            what = f"depth / {self.depth_scale:g} m"
        fill = "holes filled with IP-Basic (fill_in_fast, extrapolate, gaussian)" if self.fill == "ipbasic" \
            else "holes not filled"
        return f"{what}; {fill}"


# per channel, the normalised value of each 8-bit level: (level / 255 - mean) / std
_IMAGENET_LUT = ((np.arange(256, dtype=np.float32)[None, :] / np.float32(255.0)
                  - np.asarray(IMAGENET_MEAN, np.float32)[:, None]) / np.asarray(IMAGENET_STD, np.float32)[:, None])
_IMAGENET_LUT.flags.writeable = False


def normalise_rgb(rgb: np.ndarray) -> np.ndarray:
    """``[H, W, 3] uint8`` image -> ``[3, H, W] float32`` network input, ``(x / 255 - mean) / std`` with the
    ImageNet statistics (a table look-up per channel)."""
    image = np.asarray(rgb)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an [H, W, 3] uint8 image, got {image.dtype} {image.shape}")
    return np.stack([_IMAGENET_LUT[c][image[..., c]] for c in range(3)])


def encode(filled: np.ndarray, K: np.ndarray, encoding: DepthEncoding) -> np.ndarray:
    """``[C, H, W] float32`` network input of a depth map whose holes are already filled (see :func:`prepare`).

    Args:
        filled: ``[H, W]`` metres, 0 = unknown. K: ``[3, 3]`` intrinsics of this map (after any resize/crop).
        encoding: the encoding.
    """
    if encoding.name == "depth":
        return scaled_depth(filled, encoding.depth_scale)[None]
    if encoding.name == "jet":
        image = jet(filled, encoding.jet_mode, encoding.jet_near, encoding.jet_far)
    else:
        image = hha(filled, K, encoding.hha_params)
    return normalise_rgb(image)


def prepare(depth: np.ndarray, encoding: DepthEncoding) -> np.ndarray:
    """``[H, W] float32`` metres: the map with its holes filled as the encoding says (the step before
    any resampling and :func:`encode`)."""
    return fill_holes(depth, encoding.fill)


def encode_torch(depth, encoding: DepthEncoding):
    """Differentiable network input of ``depth [B, 1, H, W]`` metres: ``jet`` or ``depth`` (stage 3).

    Matches :func:`encode` up to JET's 8-bit rounding. No hole filling here: a completion network's output is
    dense. Raises ValueError for ``hha`` (computed outside the graph).
    """
    import torch

    if encoding.name == "depth":
        return torch.where(depth > 0, depth / encoding.depth_scale, torch.zeros_like(depth))
    if encoding.name == "jet":
        rgb = jet_torch(depth, encoding.jet_mode, encoding.jet_near, encoding.jet_far)
        mean = torch.tensor(IMAGENET_MEAN, dtype=rgb.dtype, device=rgb.device).view(1, 3, 1, 1)
        std = torch.tensor(IMAGENET_STD, dtype=rgb.dtype, device=rgb.device).view(1, 3, 1, 1)
        return (rgb - mean) / std
    raise ValueError("hha is not differentiable: use jet or depth for an end-to-end depth input")
