"""HHA (Gupta, Girshick, Arbelaez and Malik, ECCV 2014): horizontal disparity, height above ground, angle with
gravity, as three 8-bit channels; vectorised, with driving-scene constants.

The algorithm is the reference MATLAB code's (``saveHHA`` / ``processDepthImage``):

1. Point cloud ``X = (u - cx) Z / fx``, ``Y = (v - cy) Z / fy`` (camera x right, y down, z forward).
2. Surface normals by a least-squares plane fit ``a X/Z + b Y/Z + c = 1/Z`` over a square window around each
   pixel (7x7 for the angle channel, 21x21 for the gravity estimate); pixels without depth drop out of the
   sums. The normal ``(a, b, c)`` of the plane ``aX + bY + cZ = 1`` points away from the camera.
3. Gravity: start from the camera's y axis (down); two stages (45 then 15 degrees), 5 iterations each: the
   normals within the threshold of the current direction ("floors") and within the threshold of its
   perpendicular plane ("walls") give ``A = Nw Nw^T - Nf Nf^T``; the eigenvector of A's smallest eigenvalue,
   sign kept, is the new direction.
4. Channels: disparity-like ``scale / max(Z, min_depth)``; the height above the ground along gravity in
   ``height_unit`` steps; the angle between the normal and gravity in degrees plus 38 (floor 38, wall 128,
   ceiling 218). Each rounded and clipped to 0..255.

How this differs from the reference, and why:

- The window sums come from integral images in float64 (the reference box-filters in MATLAB), and the
  gravity estimate reads the 21x21 normals on a grid of every ``gravity_stride``-th pixel: the estimate is a
  3x3 eigenproblem over the normals, and a quarter of a million of them say no more than 30 thousand.
  A 1242x375 frame takes about 50 ms on one core (``bench/bench_encodings.py``); the popular Python port took
  5.8 s for 640x480.
- The gravity estimate leaves out the worse-fitting half of the windows (by the plane fit's residual): a
  window across the edge of two surfaces, a road meeting a wall, fits a normal between the two, which the
  reference counts as a floor and which tilts its estimate by half a degree on a clean road-and-wall scene;
  without them the error is below 0.001 degree.
- **Constants.** The reference constants are indoor (NYU) ones: ``31000 / max(Z_cm, 100)`` maps a 5 to 80 m
  street to 62 down to 4, and heights in centimetres saturate at 2.55 m (every truck, building and pole).
  :data:`HHA_DRIVING` (the default) uses ``R = 765 / max(Z, 3 m)`` (255 at 3 m and nearer, 128 at 6 m, 26 at
  30 m, 10 at 80 m: KITTI's nearest road pixels are about 5 m away) and ``G`` in 5 cm steps (up to 12.75 m).
  :data:`HHA_INDOOR` holds the reference constants.
- **Ground.** The reference takes the lowest point of the cloud (and assumes 1.3 m below the camera when the
  lowest point is less than 0.9 m below it): one stray stereo match under the road shifts every height.
  ``ground="camera"`` (default) puts the ground ``camera_height`` below the camera (KITTI: 1.65 m);
  ``ground="estimate"`` takes the ``ground_percentile``-th percentile of the heights of floor-like pixels
  (normal within 20 degrees of gravity) at least 0.5 m below the camera, falling back to the camera height
  when fewer than 1 % of the pixels are floor-like; ``ground="minimum"`` is the reference rule.
- Pixels without depth (after hole filling, normally none) get 0 in all three channels; pixels whose window
  has too few points for a plane get angle channel 0 (the reference's ``uint8(NaN)``).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import cv2
import numpy as np

GROUND_MODES = ("camera", "estimate", "minimum")
GRAVITY_MODES = ("estimate", "camera")


@dataclasses.dataclass(frozen=True)
class HHAParams:
    """Constants of the HHA encoding (see the module doc).

    Attributes:
        disparity_scale: metres; ``R = disparity_scale / max(Z, min_depth)``.
        min_depth: metres; nearer depth saturates R.
        height_unit: metres per step of G.
        angle_offset: degrees added to the angle (B).
        ground: ``camera``, ``estimate`` or ``minimum`` (the reference's rule).
        camera_height: metres of the camera above the ground (``camera``; fallback of ``estimate``).
        ground_percentile: percentile of floor-like heights taken as the ground (``estimate``).
        gravity: ``estimate`` (the reference's iterative estimate) or ``camera`` (the camera's y axis).
        normal_window: side of the plane-fit window of the angle channel (odd; reference 7).
        gravity_window: side of the window of the normals the gravity estimate uses (odd; reference 21).
        gravity_stride: grid step of the normals the gravity estimate reads.
    """

    disparity_scale: float = 765.0
    min_depth: float = 3.0
    height_unit: float = 0.05
    angle_offset: float = 38.0
    ground: Literal["camera", "estimate", "minimum"] = "camera"
    camera_height: float = 1.65
    ground_percentile: float = 10.0
    gravity: Literal["estimate", "camera"] = "estimate"
    normal_window: int = 7
    gravity_window: int = 21
    gravity_stride: int = 4

    def __post_init__(self) -> None:
        if self.ground not in GROUND_MODES:
            raise ValueError(f"hha ground must be one of {', '.join(GROUND_MODES)}, got {self.ground!r}")
        if self.gravity not in GRAVITY_MODES:
            raise ValueError(f"hha gravity must be one of {', '.join(GRAVITY_MODES)}, got {self.gravity!r}")
        for name in ("normal_window", "gravity_window"):
            w = getattr(self, name)
            if w < 3 or w % 2 == 0:
                raise ValueError(f"hha {name} must be odd and >= 3, got {w}")
        if min(self.disparity_scale, self.min_depth, self.height_unit, self.gravity_stride) <= 0:
            raise ValueError("hha disparity_scale, min_depth, height_unit and gravity_stride must be > 0")


#: driving scenes (the default): see the module doc.
HHA_DRIVING = HHAParams()
#: the reference (indoor, NYU) constants: 31000 / max(Z_cm, 100), heights in cm, ground at the lowest point.
HHA_INDOOR = HHAParams(disparity_scale=310.0, min_depth=1.0, height_unit=0.01, ground="minimum")

# angle thresholds (degrees) and iterations of the gravity estimate, as in the reference
_GRAVITY_STAGES = ((45.0, 5), (15.0, 5))
_FLOOR_DEG = 20.0           # "floor-like" normal for the ground estimate
_BELOW_CAMERA_M = 0.5       # floor-like pixels must be this far below the camera to count as ground
_MIN_FLOOR_SHARE = 0.01


class _WindowSums:
    """Plane-fit sums over the ``side x side`` window around every pixel, in window-centred coordinates.

    With ``x = X/Z``, ``y = Y/Z`` and ``w = 1/Z``, the fit needs the sums of ``1, dx, dy, dx^2, dx dy, dy^2,
    w, w dx, w dy`` over the window's pixels with depth, where ``dx = x - x_centre`` (``(u - u_c) / fx``, the
    same for every window). Each is a separable correlation (``cv2.sepFilter2D``) of the mask or of ``w``
    with ``1`` or ``d / f`` or ``(d / f)^2`` along each axis, so float32 suffices: nothing is large and cancels.
    """

    def __init__(self, depth: np.ndarray, fx: float, fy: float, side: int, squares: bool = False) -> None:
        r = side // 2
        valid = depth > 0
        m = valid.astype(np.float32)
        w = np.divide(np.float32(1.0), depth, out=np.zeros(depth.shape, np.float32), where=valid)
        one = np.ones(side, np.float32)
        d = np.arange(-r, r + 1, dtype=np.float32)
        kx, ky = d / np.float32(fx), d / np.float32(fy)

        def corr(image: np.ndarray, along_x: np.ndarray, along_y: np.ndarray) -> np.ndarray:
            return cv2.sepFilter2D(image, cv2.CV_32F, along_x, along_y, borderType=cv2.BORDER_CONSTANT)

        self.n = corr(m, one, one)
        self.x, self.y = corr(m, kx, one), corr(m, one, ky)
        self.xx, self.xy, self.yy = corr(m, kx * kx, one), corr(m, kx, ky), corr(m, one, ky * ky)
        self.w, self.xw, self.yw = corr(w, one, one), corr(w, kx, one), corr(w, one, ky)
        self.ww = corr(w * w, one, one) if squares else None


def _plane_fit(depth: np.ndarray, K: np.ndarray, side: int, residual: bool = False):
    """Least-squares planes ``aX + bY + cZ = 1`` over ``side x side`` windows.

    Returns ``(a, b, c, bad)`` (``[H, W] float32`` each, ``bad`` True where the window holds fewer than 3
    points or collinear ones), and with ``residual`` also the fit's residual variance of ``1/Z`` relative to
    ``mean(1/Z)^2``. ``(a, b, c)`` points away from the camera. Written with in-place operations: this is
    most of HHA's time.
    """
    h, w = depth.shape
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    s = _WindowSums(depth, fx, fy, side, squares=residual)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_n = np.divide(np.float32(1.0), s.n)
        mx, my, mw = s.x * inv_n, s.y * inv_n, s.w * inv_n
        cxx = s.xx * inv_n
        cxx -= mx * mx
        cxy = s.xy * inv_n
        cxy -= mx * my
        cyy = s.yy * inv_n
        cyy -= my * my
        cxw = s.xw * inv_n
        cxw -= mx * mw
        cyw = s.yw * inv_n
        cyw -= my * mw
        det = cxx * cyy
        det -= cxy * cxy
        a = cyy * cxw
        a -= cxy * cyw
        a /= det
        b = cxx * cyw
        b -= cxy * cxw
        b /= det
        bad = s.n < 2.5
        scale = cxx + cyy
        scale *= scale
        scale *= np.float32(1e-6)
        bad |= ~(det > scale)
        res = None
        if residual:
            res = (s.ww * inv_n - mw * mw - a * cxw - b * cyw) / (mw * mw)
        # w = a dx + b dy + c_local around the centre; in global coordinates c = c_local - a x_c - b y_c
        mx += ((np.arange(w, dtype=np.float32) - np.float32(cx)) / np.float32(fx))[None, :]
        my += ((np.arange(h, dtype=np.float32) - np.float32(cy)) / np.float32(fy))[:, None]
        mx *= a
        my *= b
        c = mw
        c -= mx
        c -= my
    return (a, b, c, bad, res) if residual else (a, b, c, bad)


def _normals(depth: np.ndarray, K: np.ndarray, side: int, residual: bool = False):
    """``[H, W, 3] float32`` unit normals of :func:`_plane_fit`'s planes, NaN where ``bad`` (and the residual)."""
    a, b, c, bad, *res = _plane_fit(depth, K, side, residual)
    normal = np.stack([a, b, c], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        normal /= np.sqrt(a * a + b * b + c * c)[..., None]
    normal[bad] = np.nan
    return (normal, res[0]) if residual else normal


def plane_normals(depth: np.ndarray, K: np.ndarray, window: int = 7) -> np.ndarray:
    """``[H, W, 3] float32`` unit surface normals (pointing away from the camera) by a plane fit over
    ``window x window`` pixels; NaN where the window holds too few points.

    Args:
        depth: ``[H, W]`` metres, 0 = unknown. K: ``[3, 3]`` intrinsics, pixels.
    """
    if window < 3 or window % 2 == 0:
        raise ValueError(f"window must be odd and >= 3, got {window}")
    return _normals(np.asarray(depth, np.float32), np.asarray(K, np.float64), window)


def estimate_gravity(normals: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """``[3] float64`` unit gravity direction (pointing down) from normals (``[..., 3]``, NaN ignored).

    The reference's iterative estimate (see the module doc); keeps ``start`` (default the camera's y axis)
    when a stage finds no normal to use.
    """
    g = np.array([0.0, 1.0, 0.0]) if start is None else np.asarray(start, np.float64)
    nn = normals.reshape(-1, 3).astype(np.float64)
    nn = nn[np.isfinite(nn).all(axis=1)]
    for thresh, iterations in _GRAVITY_STAGES:
        cos_t, sin_t = np.cos(np.radians(thresh)), np.sin(np.radians(thresh))
        for _ in range(iterations):
            d = np.abs(nn @ g)
            floors, walls = nn[d > cos_t], nn[d < sin_t]
            if len(floors) + len(walls) == 0:
                break
            A = walls.T @ walls - floors.T @ floors
            values, vectors = np.linalg.eigh(A)
            new = vectors[:, np.argmin(values)]
            g = new * (1.0 if new @ g >= 0 else -1.0)
    return g / np.linalg.norm(g)


def hha(depth: np.ndarray, K: np.ndarray, params: HHAParams = HHA_DRIVING) -> np.ndarray:
    """``[H, W, 3] uint8`` HHA image of a (hole-filled) depth map.

    Args:
        depth: ``[H, W]`` metres, 0 = unknown (any float or integer dtype).
        K: ``[3, 3]`` intrinsics of the camera, pixels (after any resize or crop of the map).
        params: the constants; :data:`HHA_DRIVING` by default.

    Returns:
        channels (horizontal disparity, height above ground, angle with gravity + offset); see the module doc.
    """
    z = np.asarray(depth, dtype=np.float32)
    if z.ndim != 2:
        raise ValueError(f"hha expects an [H, W] depth map, got shape {z.shape}")
    K = np.asarray(K, dtype=np.float64)
    valid = z > 0
    a, b, c, bad = _plane_fit(z, K, params.normal_window)
    g = gravity_direction(z, K, params) if params.gravity == "estimate" else np.array([0.0, 1.0, 0.0])

    h, w = z.shape
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    gx = np.float32(g[0] / fx) * (np.arange(w, dtype=np.float32) - np.float32(cx))
    gy = np.float32(g[1] / fy) * (np.arange(h, dtype=np.float32) - np.float32(cy))
    # height relative to the camera along gravity (up positive): -(P . g) with P = Z (x, y, 1)
    height = -z * (gx[None, :] + gy[:, None] + np.float32(g[2]))

    with np.errstate(divide="ignore", invalid="ignore"):
        cos_angle = a * np.float32(g[0])
        cos_angle += b * np.float32(g[1])
        cos_angle += c * np.float32(g[2])
        a *= a
        b *= b
        c *= c
        a += b
        a += c
        cos_angle /= np.sqrt(a, out=a)
        np.clip(cos_angle, -1.0, 1.0, out=cos_angle)
        angle = np.degrees(np.arccos(cos_angle, out=cos_angle), out=cos_angle)
    angle[bad] = np.nan
    ground = _ground(height, angle, valid, params)

    out = np.zeros((h, w, 3), np.uint8)
    disparity = np.float32(params.disparity_scale) / np.maximum(z, np.float32(params.min_depth))
    out[..., 0] = np.clip(np.rint(disparity), 0, 255)
    height -= np.float32(ground)
    height /= np.float32(params.height_unit)
    out[..., 1] = np.clip(np.rint(height, out=height), 0, 255, out=height)
    angle += np.float32(params.angle_offset)
    angle[~np.isfinite(angle)] = 0
    out[..., 2] = np.clip(np.rint(angle, out=angle), 0, 255, out=angle)
    out[~valid] = 0
    return out


def gravity_direction(z: np.ndarray, K: np.ndarray, params: HHAParams = HHA_DRIVING) -> np.ndarray:
    """``[3]`` unit gravity (down) of a depth map as :func:`hha` estimates it: from the normals of the
    ``gravity_window`` support, read on a grid, the better-fitting half of them. The map is
    sampled every ``gravity_stride`` pixels (K scaled alike) and fitted over ``gravity_window / stride``
    windows, the same support with fewer points (a 21x21 window at stride 4 becomes 5x5 of every 4th pixel)."""
    s = params.gravity_stride
    side = max(3, (params.gravity_window // s) | 1)
    Ks = np.array([[K[0, 0] / s, 0, K[0, 2] / s], [0, K[1, 1] / s, K[1, 2] / s], [0, 0, 1]])
    normals, residual = _normals(np.ascontiguousarray(z[::s, ::s]), Ks, side, residual=True)
    # windows across the edge of two surfaces (a road meeting a wall) fit no plane well; their normals lean
    # between the two and bias the estimate: keep the better-fitting half
    finite = np.isfinite(residual) & np.isfinite(normals).all(axis=-1)
    if finite.any():
        normals = normals[finite & (residual <= np.median(residual[finite]))]
    return estimate_gravity(normals)


def _ground(height: np.ndarray, angle: np.ndarray, valid: np.ndarray, params: HHAParams) -> float:
    """The ground's height relative to the camera (negative: below it), in metres."""
    if params.ground == "camera" or not valid.any():
        return -params.camera_height
    if params.ground == "minimum":
        lowest = float(height[valid].min())
        return lowest if lowest <= -0.9 else -1.3  # the reference's metres: 90 cm, 130 cm
    # estimate: floor-like pixels well below the camera, on a 2-pixel grid
    hs, an, vs = height[::2, ::2], angle[::2, ::2], valid[::2, ::2]
    floor = vs & (an < _FLOOR_DEG) & (hs < -_BELOW_CAMERA_M)
    if floor.sum() < _MIN_FLOOR_SHARE * vs.sum():
        return -params.camera_height
    return float(np.percentile(hs[floor], params.ground_percentile))
