"""JET: a colour map of normalised depth or of normalised inverse depth (disparity-like), 3 channels.

The SSMA authors fill the holes (IP-Basic), normalise, apply the JET colour map and feed the three channels;
for Cityscapes they normalised the *disparity*, so near is red. Both are selectable here:

* ``mode="inverse"`` (default, the Cityscapes look): ``t = (1/z - 1/far) / (1/near - 1/far)``, near = red;
* ``mode="depth"``: ``t = (z - near) / (far - near)``, near = blue (ScanNet's ``mm / 7000`` is this with
  near 0 and far 7 m).

``t`` is clipped to 0..1. A pixel without depth (0) counts as infinitely far: ``t = 0`` (dark blue) in
inverse mode, ``t = 1`` (dark red) in depth mode, which is what the sky of a driving scene is.

The colour map is MATLAB's/matplotlib's piecewise-linear ``jet`` (``r = clip(1.5 - |4t - 3|)``,
``g = clip(1.5 - |4t - 2|)``, ``b = clip(1.5 - |4t - 1|)``), computed in closed form, so that the NumPy
version used by the data pipeline and the differentiable torch version of stage 3 agree exactly. Channels
are in RGB order (the authors used OpenCV's BGR; a network does not care as long as training and inference
agree, which :func:`depthseg.encodings.depth_input` guarantees).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

#: driving-scene defaults, metres: KITTI's nearest road pixels are 5-6 m away (inverse mode: 10 m maps to 0.37, 40 m to
#: 0.05), its lidar reaches 80-120 m.
JET_NEAR_M = 4.0
JET_FAR_M = 80.0
JET_MODES = ("inverse", "depth")

JetMode = Literal["inverse", "depth"]


def normalise(depth: np.ndarray, mode: JetMode = "inverse", near: float = JET_NEAR_M,
              far: float = JET_FAR_M) -> np.ndarray:
    """``[H, W] float32`` in 0..1: the normalised depth (``mode="depth"``) or inverse depth (``"inverse"``).

    Args:
        depth: ``[H, W]`` metres, 0 = unknown (treated as infinitely far).
        mode: ``"inverse"`` or ``"depth"``. near, far: the metres mapped to the ends of the range.
    """
    if mode not in JET_MODES:
        raise ValueError(f"jet mode must be one of {', '.join(JET_MODES)}, got {mode!r}")
    if not 0 < near < far:
        raise ValueError(f"jet needs 0 < near < far, got near={near}, far={far}")
    z = np.asarray(depth, dtype=np.float32)
    valid = z > 0
    if mode == "inverse":
        inv = np.divide(1.0, z, out=np.zeros_like(z), where=valid)
        t = (inv - np.float32(1.0 / far)) / np.float32(1.0 / near - 1.0 / far)
    else:
        t = np.where(valid, (z - np.float32(near)) / np.float32(far - near), np.float32(1.0))
    return np.clip(t, 0.0, 1.0).astype(np.float32, copy=False)


def jet_colormap(t: np.ndarray) -> np.ndarray:
    """``[..., 3] float32`` RGB in 0..1 of values ``t`` in 0..1 (0 dark blue, 0.5 green-yellow, 1 dark red)."""
    t = np.asarray(t, dtype=np.float32)[..., None]
    centres = np.array([3.0, 2.0, 1.0], np.float32)  # r, g, b
    return np.clip(1.5 - np.abs(4.0 * t - centres), 0.0, 1.0).astype(np.float32, copy=False)


#: ``[256, 3] uint8`` the colour map at t = 0, 1/255, ..., 1
JET_LUT = np.rint(jet_colormap(np.arange(256, dtype=np.float32) / 255.0) * 255.0).astype(np.uint8)
JET_LUT.flags.writeable = False


def jet(depth: np.ndarray, mode: JetMode = "inverse", near: float = JET_NEAR_M, far: float = JET_FAR_M) -> np.ndarray:
    """``[H, W, 3] uint8`` JET image of a depth map (see the module doc for the normalisation); ``t`` is
    quantised to 256 levels and looked up in :data:`JET_LUT`."""
    t = normalise(depth, mode, near, far)
    t *= np.float32(255.0)
    return JET_LUT[np.rint(t, out=t).astype(np.uint8)]


def jet_inverse(rgb: np.ndarray) -> np.ndarray:
    """``[H, W] float32`` ``t`` in 0..1 back from a JET image (``[H, W, 3]`` uint8 or float 0..1).

    The map is invertible on its whole range: below 1/8 and above 7/8 one channel ramps alone; between, the
    channel that is neither 0 nor 1 gives ``t``. Used to check the encoding and to read JET figures back.
    """
    rgb = np.asarray(rgb)
    c = rgb.astype(np.float32) / 255.0 if rgb.dtype == np.uint8 else rgb.astype(np.float32, copy=False)
    r, g, b = c[..., 0], c[..., 1], c[..., 2]
    t = np.empty(r.shape, np.float32)
    # segments of t: [0, 1/8) b rises 0.5..1; [1/8, 3/8) g rises; [3/8, 5/8) r rises, b falls;
    # [5/8, 7/8) g falls; [7/8, 1] r falls 1..0.5
    seg_b = (g <= 0) & (r <= 0) & (b < 1)
    seg_g_up = (b >= 1) & (r <= 0)
    seg_r_up = (g >= 1) & (r < 1) & ~seg_g_up
    seg_g_down = (r >= 1) & (b <= 0) & (g > 0)
    seg_r_down = (g <= 0) & (b <= 0)
    t[:] = 0.5
    t[seg_b] = (b[seg_b] - 0.5) / 4.0
    t[seg_g_up] = (g[seg_g_up] + 0.5) / 4.0
    t[seg_r_up] = (r[seg_r_up] + 1.5) / 4.0
    t[seg_g_down] = (3.5 - g[seg_g_down]) / 4.0
    t[seg_r_down] = (4.5 - r[seg_r_down]) / 4.0
    return np.clip(t, 0.0, 1.0)


def jet_torch(depth, mode: JetMode = "inverse", near: float = JET_NEAR_M, far: float = JET_FAR_M):
    """Differentiable JET of ``depth [B, 1, H, W]`` metres (0 = unknown) -> ``[B, 3, H, W]`` RGB in 0..1.

    The same normalisation and colour map as :func:`jet` (without the 8-bit rounding), for stage 3, where
    the SCADC depth flows into the segmenter and gradients flow back.
    """
    import torch

    if mode not in JET_MODES:
        raise ValueError(f"jet mode must be one of {', '.join(JET_MODES)}, got {mode!r}")
    valid = depth > 0
    if mode == "inverse":
        inv = torch.where(valid, 1.0 / depth.clamp_min(1e-6), torch.zeros_like(depth))
        t = (inv - 1.0 / far) / (1.0 / near - 1.0 / far)
    else:
        t = torch.where(valid, (depth - near) / (far - near), torch.ones_like(depth))
    t = t.clamp(0.0, 1.0)
    centres = torch.tensor([3.0, 2.0, 1.0], dtype=depth.dtype, device=depth.device).view(1, 3, 1, 1)
    return (1.5 - (4.0 * t - centres).abs()).clamp(0.0, 1.0)
