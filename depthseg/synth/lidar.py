"""A Velodyne HDL-64E: 64 beams from +2.0 to -24.8 degrees, 0.09 degree azimuth steps, a few cm of range
noise, nothing from the sky or beyond 120 m; and KITTI's semi-dense ground truth from accumulated scans.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from depthseg.geometry.projection import depth_map_from_pixels
from depthseg.io.calibration import CameraCalib
from depthseg.synth.raycast import SphericalGrid, cast
from depthseg.synth.scene import Scene

BEAMS = 64
TOP_ELEVATION_DEG = 2.0
BOTTOM_ELEVATION_DEG = -24.8
AZIMUTH_STEP_DEG = 0.09
MAX_RANGE = 120.0  # metres
RANGE_NOISE = 0.02  # metres, standard deviation


@dataclass(frozen=True)
class LidarSpec:
    """Geometry and noise of the scanner.

    Attributes:
        azimuth_half_deg: the scan covers azimuths ``-half .. +half`` degrees around the forward axis (KITTI's
            cameras see about +-41 degrees; the default leaves a margin).
        range_noise: standard deviation of the range noise, metres.
        max_range: no return beyond this range, metres.
        dropout: share of returns lost at random (the real scanner misses a few per cent).
    """

    azimuth_half_deg: float = 50.0
    range_noise: float = RANGE_NOISE
    max_range: float = MAX_RANGE
    dropout: float = 0.05

    @property
    def elevations_deg(self) -> np.ndarray:
        """``[64]`` beam elevations, degrees, from the top beam down."""
        return np.linspace(TOP_ELEVATION_DEG, BOTTOM_ELEVATION_DEG, BEAMS)

    @property
    def azimuths_deg(self) -> np.ndarray:
        """``[C]`` azimuths of the firing steps, degrees (0 = forward, positive = left)."""
        n = int(round(self.azimuth_half_deg / AZIMUTH_STEP_DEG))
        return np.arange(-n, n + 1) * AZIMUTH_STEP_DEG


class Lidar:
    """Casts scans of a scene; the beam grid is built once.

    Args:
        spec: the scanner.
        velo_height: height of the scanner above the road, metres.
    """

    def __init__(self, spec: LidarSpec, velo_height: float) -> None:
        self.spec = spec
        self.velo_height = velo_height
        # the grid is stored right to left (azimuth increasing = towards +y) as SphericalGrid wants
        self.grid = SphericalGrid(np.deg2rad(spec.elevations_deg), np.deg2rad(spec.azimuths_deg))

    def scan(self, scene: Scene, time_s: float, rng: np.random.Generator) -> np.ndarray:
        """One scan at ``time_s`` seconds.

        Returns:
            ``[N, 4] float32`` points ``(x, y, z, reflectance)`` in the Velodyne frame (metres, 0..1), ordered
            beam by beam from the top beam down, by azimuth within a beam.
        """
        prims = scene.prims
        params = prims.at(time_s)
        origin = scene.velo_position(time_s, self.velo_height)
        hits = cast(self.grid, origin, prims, params, scene.street.road_half, max_t=self.spec.max_range)
        hit = (hits.pid >= 0) & (hits.t <= self.spec.max_range)
        hit &= rng.random(hit.shape) >= self.spec.dropout
        r = hits.t[hit].astype(np.float64)
        r = r + rng.normal(0.0, self.spec.range_noise, r.shape)
        d = self.grid.d[:, hit].astype(np.float64)
        refl_table = np.concatenate([prims.reflectance, [0.25, 0.45]])
        refl = np.clip(refl_table[hits.pid[hit]] + rng.normal(0.0, 0.03, r.shape), 0.0, 1.0)
        return np.column_stack([d[0] * r, d[1] * r, d[2] * r, refl]).astype(np.float32)


def homogeneous_pixels(scan: np.ndarray, calib: CameraCalib, camera: int) -> np.ndarray:
    """``[N, 4] float32``: ``(u*w, v*w, w, x)`` of each point of a scan in camera 2 or 3 (1-based pixels, ``w``
    the camera depth, ``x`` the Velodyne x), to move scans between frames cheaply (a translation ``o`` of the
    Velodyne adds ``M[:, :3] @ o``)."""
    M = calib.velo_to_image(camera)
    out = np.empty((scan.shape[0], 4), dtype=np.float32)
    M = M.astype(np.float32)
    x, y, z = scan[:, 0], scan[:, 1], scan[:, 2]
    for i in range(3):  # elementwise rather than a BLAS product: no thread start-up for a 3x3 matrix
        out[:, i] = x * M[i, 0] + y * M[i, 1] + z * M[i, 2] + M[i, 3]
    out[:, 3] = scan[:, 0]
    return out


def sparse_depth(scan: np.ndarray, calib: CameraCalib, camera: int = 2) -> np.ndarray:
    """The scan projected into camera 2 or 3 as :func:`depthseg.geometry.projection.project_velodyne` projects
    it (points in front of the scanner and the camera, KITTI's ``round(u) - 1`` pixels, nearest point per
    pixel), in float64 elementwise rather than with a BLAS product, whose threads stall on busy cores.

    Returns:
        ``[H, W] float32`` depth in metres, 0 where no point landed.
    """
    M = calib.velo_to_image(camera)
    x, y, z = (scan[:, i].astype(np.float64) for i in range(3))
    u, v, w = (x * M[i, 0] + y * M[i, 1] + z * M[i, 2] + M[i, 3] for i in range(3))
    front = np.flatnonzero((w > 0) & (x >= 0))
    u, v, w = u[front], v[front], w[front]
    cols = np.floor(u / w + 0.5).astype(np.int64) - 1
    rows = np.floor(v / w + 0.5).astype(np.int64) - 1
    return depth_map_from_pixels(cols, rows, w.astype(np.float32), calib.image_size)


def accumulated_groundtruth(
    pixels: list[np.ndarray], offsets: list[np.ndarray], calib: CameraCalib, dense: np.ndarray, camera: int,
    tolerance: float = 0.03,
) -> np.ndarray:
    """KITTI-style semi-dense ground truth: neighbouring scans moved into this frame and projected; points that
    disagree with the scene (moving objects, occluded points) are removed, as KITTI removes them by stereo
    consistency.

    Args:
        pixels: :func:`homogeneous_pixels` of the neighbouring scans (this frame's included), each in its own
            Velodyne frame.
        offsets: ``[3]`` position of each scan's Velodyne in this frame's Velodyne frame, metres.
        calib: the camera record.
        dense: ``[H, W]`` dense ground-truth depth of the camera, metres (0 = none).
        camera: 2 or 3.
        tolerance: a point is kept where ``|depth - dense| <= tolerance * dense + 0.05`` metres.

    Returns:
        ``[H, W] float32`` depth in metres, 0 where no consistent point landed.
    """
    height, width = dense.shape
    M3 = calib.velo_to_image(camera)[:, :3]
    cols, rows, depth = [], [], []
    for uvwx, o in zip(pixels, offsets):
        shift = (M3 * o).sum(axis=1).astype(np.float32)
        w = uvwx[:, 2] + shift[2]
        sel = (w > 0) & (uvwx[:, 3] + np.float32(o[0]) >= 0)  # in front of the camera and of the scanner
        w = w[sel]
        c = np.floor((uvwx[sel, 0] + shift[0]) / w + 0.5).astype(np.int64) - 1  # KITTI's round(u) - 1
        r = np.floor((uvwx[sel, 1] + shift[1]) / w + 0.5).astype(np.int64) - 1
        inside = (c >= 0) & (c < width) & (r >= 0) & (r < height)
        cols.append(c[inside])
        rows.append(r[inside])
        depth.append(w[inside])
    cols, rows, depth = np.concatenate(cols), np.concatenate(rows), np.concatenate(depth)
    ref = dense[rows, cols]
    keep = (ref > 0) & (np.abs(depth - ref) <= tolerance * ref + 0.05)
    return depth_map_from_pixels(cols[keep], rows[keep], depth[keep], (width, height))
