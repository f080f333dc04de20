"""Vectorised ray casting of a primitive table, for a grid of rays from one origin (a camera or the lidar).

Each primitive is tested only against the rays of the grid window its bounds can reach (a pixel rectangle
for a camera, a beam/azimuth rectangle for the lidar), so the cost follows the scene's screen area rather
than primitives x rays. All arithmetic is in float32 relative to the ray origin.

Face codes of a hit (used for normals and texture coordinates): 0/1 = +x/-x, 2/3 = +y/-y, 4/5 = +z/-z
faces; 6 = the side of a vertical cylinder; 7 = a sphere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from depthseg.synth.scene import BOX, CYLINDER, SPHERE, Primitives

NEAR = 0.05  # metres: hits closer than this to the origin are ignored
_CORNER_BITS = ((np.arange(8)[:, None] >> np.arange(3)[None, :]) & 1).astype(bool)  # [8, 3]: which corner takes hi
_EDGES = np.array([(i, i | 1 << j) for i in range(8) for j in range(3) if not i >> j & 1])  # [12, 2]
FACE_NORMALS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float32)


class RayGrid:
    """A ``[R, C]`` grid of rays with a window query; subclasses say how bounds map to the grid.

    Attributes:
        d: ``[3, R, C] float32`` ray directions (the ray parameter's unit is the grid's: depth or range).
        inv: ``[3, R, C] float32`` reciprocals of ``d`` (inf where a component is 0).
    """

    def __init__(self, d: np.ndarray) -> None:
        self.d = np.ascontiguousarray(d, dtype=np.float32)
        with np.errstate(divide="ignore"):
            self.inv = (1.0 / self.d).astype(np.float32)
        self.dxy2 = self.d[0] ** 2 + self.d[1] ** 2
        self.d2 = self.dxy2 + self.d[2] ** 2
        # flat views for gathering by ray index
        self.d_flat = self.d.reshape(3, -1)
        self.inv_flat = self.inv.reshape(3, -1)
        self.dxy2_flat = self.dxy2.reshape(-1)
        self.d2_flat = self.d2.reshape(-1)
        self.shape = self.d.shape[1:]

    def windows(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """``[N, 4] int64`` grid windows ``(r0, r1, c0, c1)`` (rows ``r0:r1``, columns ``c0:c1``) that may hit
        the boxes ``[lo, hi]`` (``[N, 3]`` each, relative to the origin); empty (``r0 >= r1`` or ``c0 >= c1``)
        where a box cannot be hit."""
        raise NotImplementedError


class CameraGrid(RayGrid):
    """The pixels of a pinhole camera.

    Args:
        rays: ``[3, H, W]`` ray directions with depth as the ray parameter (:meth:`SensorRig.pixel_rays`).
        M3: ``[3, 3]`` linear part of the Velodyne -> homogeneous pixel projection (1-based pixels).
    """

    def __init__(self, rays: np.ndarray, M3: np.ndarray) -> None:
        super().__init__(rays)
        self.M3 = M3

    def windows(self, lo, hi):
        # the part of each box in front of the image plane z = NEAR: its corners there, and where its edges
        # cross that plane (projection is linear in homogeneous pixels, so edge points interpolate)
        corners = np.where(_CORNER_BITS[None], hi[:, None, :], lo[:, None, :])  # [N, 8, 3]
        # elementwise, not a BLAS product: BLAS threads stall when the cores are busy (with --workers)
        ph = np.stack([(corners * row).sum(axis=2) for row in self.M3], axis=2)
        a, b = ph[:, _EDGES[:, 0]], ph[:, _EDGES[:, 1]]  # [N, 12, 3]
        za, zb = a[..., 2:], b[..., 2:]
        crossing = (za > NEAR) != (zb > NEAR)
        with np.errstate(divide="ignore", invalid="ignore"):
            cut = a + (NEAR - za) / np.where(crossing, zb - za, 1.0) * (b - a)
        points = np.concatenate([ph, cut], axis=1)  # [N, 20, 3]
        ok = np.concatenate([ph[..., 2] > NEAR, crossing[..., 0]], axis=1)
        z = np.where(ok, np.maximum(points[..., 2], NEAR), 1.0)
        u, v = points[..., 0] / z - 1.0, points[..., 1] / z - 1.0
        height, width = self.shape
        c0 = np.clip(np.floor(np.where(ok, u, np.inf).min(axis=1)) - 1, 0, width)
        c1 = np.clip(np.ceil(np.where(ok, u, -np.inf).max(axis=1)) + 2, 0, width)
        r0 = np.clip(np.floor(np.where(ok, v, np.inf).min(axis=1)) - 1, 0, height)
        r1 = np.clip(np.ceil(np.where(ok, v, -np.inf).max(axis=1)) + 2, 0, height)
        return np.stack([r0, r1, c0, c1], axis=1).astype(np.int64)


class SphericalGrid(RayGrid):
    """A spinning lidar's beams (rows, elevation descending) x azimuth steps (columns, ascending).

    Args:
        elevation: ``[R]`` beam elevations, radians, strictly decreasing.
        azimuth: ``[C]`` azimuths, radians, increasing, within (-pi/2, pi/2) (0 = forward, +y = left).
    """

    def __init__(self, elevation: np.ndarray, azimuth: np.ndarray) -> None:
        el, az = np.meshgrid(elevation, azimuth, indexing="ij")
        super().__init__(np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]))
        self.elevation = np.asarray(elevation)
        self.azimuth = np.asarray(azimuth)
        self._neg_el = -self.elevation  # increasing, for searchsorted
        self._margin = 1e-6

    def windows(self, lo, hi):
        x0 = np.maximum(lo[:, 0], 1e-3)
        xs = np.stack([x0, hi[:, 0], x0, hi[:, 0]], axis=1)
        ys = np.stack([lo[:, 1], lo[:, 1], hi[:, 1], hi[:, 1]], axis=1)
        az = np.arctan2(ys, xs)
        near_x = np.where((lo[:, 0] <= 0) & (0 <= hi[:, 0]), 0.0, np.minimum(np.abs(lo[:, 0]), np.abs(hi[:, 0])))
        near_y = np.where((lo[:, 1] <= 0) & (0 <= hi[:, 1]), 0.0, np.minimum(np.abs(lo[:, 1]), np.abs(hi[:, 1])))
        rho_min, rho_max = np.hypot(near_x, near_y), np.hypot(xs, ys).max(axis=1)
        el_hi = np.arctan2(hi[:, 2], np.where(hi[:, 2] > 0, rho_min, rho_max))
        el_lo = np.arctan2(lo[:, 2], np.where(lo[:, 2] < 0, rho_min, rho_max))
        m = self._margin
        c0 = np.searchsorted(self.azimuth, az.min(axis=1) - m)
        c1 = np.searchsorted(self.azimuth, az.max(axis=1) + m, side="right")
        r0 = np.searchsorted(self._neg_el, -el_hi - m)
        r1 = np.searchsorted(self._neg_el, -el_lo + m, side="right")
        c1[hi[:, 0] <= 0] = 0
        return np.stack([r0, r1, c0, c1], axis=1).astype(np.int64)


@dataclass
class Hits:
    """Nearest hit of every ray of a grid.

    Attributes:
        t: ``[R, C] float32`` ray parameter of the hit (camera depth or lidar range), inf = no hit.
        pid: ``[R, C] int32`` primitive index; ``N`` = road ground, ``N + 1`` = terrain ground, -1 = none.
        face: ``[R, C] int8`` face code (see the module docstring).
    """

    t: np.ndarray
    pid: np.ndarray
    face: np.ndarray


def _window_pairs(wins: np.ndarray, ks: np.ndarray, width: int):
    """Every (ray, primitive) pair of the primitives ``ks``' windows, grouped by primitive.

    Returns:
        ``(flat ray index [P], primitive index [P], expand)``, where ``expand(values)`` turns ``[N]`` values of
        every primitive into ``[P] float32`` values of the pairs.
    """
    r0, r1, c0, c1 = wins[ks].T
    cols = c1 - c0
    sizes = (r1 - r0) * cols
    off = np.arange(int(sizes.sum())) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    cols = np.repeat(cols, sizes)
    pix = (np.repeat(r0, sizes) + off // cols) * width + np.repeat(c0, sizes) + off % cols

    def expand(values: np.ndarray) -> np.ndarray:
        return np.repeat(values[ks].astype(np.float32), sizes)

    return pix, np.repeat(ks, sizes), expand


def _boxes(grid: RayGrid, pix, expand, lo, hi):
    """Slab test of rays against boxes ``[lo, hi]`` (relative to the origin): ``(ok, t, face)`` of the pairs."""
    tfar = tnear = None
    for axis in range(3):
        inv = grid.inv_flat[axis][pix]
        a, b = expand(lo[:, axis]) * inv, expand(hi[:, axis]) * inv
        near, far = np.minimum(a, b), np.maximum(a, b)
        if axis == 0:
            tnear, tfar, face = near, far, np.zeros(near.shape, np.int8)
        else:
            np.minimum(tfar, far, out=tfar)
            face[near > tnear] = 2 * axis  # NaN (a ray in a face's plane) is never greater
            np.maximum(tnear, near, out=tnear)
    ok = np.flatnonzero((tnear <= tfar) & (tnear > NEAR))
    face = face[ok]
    d = grid.d_flat.reshape(-1)[face.astype(np.int64) // 2 * grid.d_flat.shape[1] + pix[ok]]
    face += d > 0
    return ok, tnear[ok], face


def _cylinders(grid: RayGrid, pix, kp, rel, z_origin):
    """Vertical cylinders (side, and the top cap where it lies below the origin): ``(t, face)`` per pair."""
    cx, cy, r = rel[kp, 0], rel[kp, 1], rel[kp, 2]
    z0, z1 = rel[kp, 3] - z_origin, rel[kp, 4] - z_origin
    dx, dy, dz = grid.d_flat[0][pix], grid.d_flat[1][pix], grid.d_flat[2][pix]
    c = (cx * cx + cy * cy - r * r)
    a = grid.dxy2_flat[pix]
    b = (-2.0 * cx).astype(np.float32) * dx + (-2.0 * cy).astype(np.float32) * dy
    disc = b * b - (4.0 * c).astype(np.float32) * a
    t = (-b - np.sqrt(disc)) / (2.0 * a)
    z = t * dz
    t = np.where((disc >= 0) & (t > NEAR) & (z >= z0) & (z <= z1), t, np.float32(np.inf))
    face = np.full(t.shape, 6, np.int8)
    cap = np.flatnonzero(z1 < 0)  # the top cap, seen from above
    if cap.size:
        tc = z1[cap].astype(np.float32) * grid.inv_flat[2][pix[cap]]
        inside = (tc * dx[cap] - cx[cap]) ** 2 + (tc * dy[cap] - cy[cap]) ** 2 <= r[cap] * r[cap]
        tc = np.where(inside & (tc > NEAR), tc, np.float32(np.inf))
        better = tc < t[cap]
        t[cap[better]] = tc[better]
        face[cap[better]] = 4
    ok = np.flatnonzero(np.isfinite(t))
    return ok, t[ok], face[ok]


def _spheres(grid: RayGrid, pix, kp, rel, z_origin):
    """Spheres: ``(t, face)`` per pair."""
    cx, cy, cz, r = rel[kp, 0], rel[kp, 1], rel[kp, 2] - z_origin, rel[kp, 3]
    c = cx * cx + cy * cy + cz * cz - r * r
    b = ((-2.0 * cx).astype(np.float32) * grid.d_flat[0][pix] + (-2.0 * cy).astype(np.float32) * grid.d_flat[1][pix]
         + (-2.0 * cz).astype(np.float32) * grid.d_flat[2][pix])
    a = grid.d2_flat[pix]
    disc = b * b - (4.0 * c).astype(np.float32) * a
    t = (-b - np.sqrt(disc)) / (2.0 * a)
    ok = np.flatnonzero((disc >= 0) & (t > NEAR))
    return ok, t[ok], np.full(ok.shape, 7, np.int8)


def cast(grid: RayGrid, origin: np.ndarray, prims: Primitives, params: np.ndarray, road_half: float,
         max_t: float = np.inf) -> Hits:
    """Cast every ray of ``grid`` from ``origin`` against the ground plane (z = 0) and the primitives.

    All (ray, primitive) pairs of the primitives' windows are tested at once, kind by kind, and the nearest
    hit of each ray is kept (ties between primitives go to the later one, the ground plane wins ties).

    Args:
        grid: the rays.
        origin: ``[3]`` world position of the ray origin, metres.
        prims: the primitive table.
        params: ``[N, 6]`` primitive parameters at this instant (:meth:`Primitives.at`).
        road_half: ground hits with ``|y| < road_half`` are road, others terrain.
        max_t: primitives whose bounds lie entirely farther than this are skipped.

    Returns:
        the nearest hit of each ray.
    """
    n = len(prims)
    height, width = grid.shape
    # the ground plane
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = np.float32(-origin[2]) * grid.inv[2]
        tg[~(tg > NEAR)] = np.inf
        yg = np.float32(origin[1]) + tg * grid.d[1]
    pid = np.full(grid.shape, -1, dtype=np.int32)
    pid[np.isfinite(tg)] = n + 1
    pid[np.isfinite(tg) & (np.abs(yg) < road_half)] = n
    hits = Hits(tg, pid, np.full(grid.shape, 4, dtype=np.int8))

    lo, hi = prims.bounds(params)
    lo = lo - origin
    hi = hi - origin
    rel = params.copy()
    rel[:, :2] -= origin[:2]
    # nearest point of each bound to the origin: skip what lies beyond max_t
    near = np.linalg.norm(np.clip(0.0, lo, hi), axis=1)
    wins = grid.windows(lo, hi)
    todo = (near < max_t) & (wins[:, 0] < wins[:, 1]) & (wins[:, 2] < wins[:, 3])
    # a ray from inside a cylinder's or sphere's footprint would see its inside: never the case in a street
    c = rel[:, 0] ** 2 + rel[:, 1] ** 2 - rel[:, 2] ** 2
    todo[prims.kind == CYLINDER] &= c[prims.kind == CYLINDER] > 0
    c = rel[:, 0] ** 2 + rel[:, 1] ** 2 + (rel[:, 2] - origin[2]) ** 2 - rel[:, 3] ** 2
    todo[prims.kind == SPHERE] &= c[prims.kind == SPHERE] > 0
    found = []
    with np.errstate(divide="ignore", invalid="ignore"):
        for kind in (BOX, CYLINDER, SPHERE):
            ks = np.flatnonzero(todo & (prims.kind == kind))
            if not ks.size:
                continue
            pix, kp, expand = _window_pairs(wins, ks, width)
            if kind == BOX:
                ok, t, face = _boxes(grid, pix, expand, lo, hi)
            elif kind == CYLINDER:
                ok, t, face = _cylinders(grid, pix, kp, rel, origin[2])
            else:
                ok, t, face = _spheres(grid, pix, kp, rel, origin[2])
            found.append((pix[ok], kp[ok], t, face))
    if found:
        pix, kp, t, face = (np.concatenate(x) for x in zip(*found))
        flat_t = hits.t.reshape(-1)
        ground = flat_t[pix]
        best = flat_t.copy()
        np.minimum.at(best, pix, t)
        win = (t == best[pix]) & (t < ground)
        pix = pix[win]
        flat_t[pix] = t[win]
        hits.pid.reshape(-1)[pix] = kp[win]
        hits.face.reshape(-1)[pix] = face[win]
    return hits


def hit_normals(hits: Hits, grid: RayGrid, origin: np.ndarray,
                params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World hit points and unit normals.

    Returns:
        ``(points [3, R, C] float32 world metres, normals [3, R, C] float32)``; undefined where there is no hit.
    """
    t = np.where(np.isfinite(hits.t), hits.t, 0).astype(np.float32)
    points = grid.d * t + origin.astype(np.float32)[:, None, None]
    normals = FACE_NORMALS[np.minimum(hits.face, 5)].transpose(2, 0, 1).copy()
    for code, ncomp in ((6, 2), (7, 3)):
        m = hits.face == code
        if not m.any():
            continue
        pid = hits.pid[m]
        c = params[pid, :ncomp].T.astype(np.float32)  # cylinder axis (x, y) or sphere centre (x, y, z)
        v = points[:ncomp, m] - c
        v /= np.maximum(np.linalg.norm(v, axis=0), 1e-6)
        normals[:, m] = 0
        normals[:ncomp, m] = v
    return points, normals
