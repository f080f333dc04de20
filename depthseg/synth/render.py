"""Camera rendering: colour image, Cityscapes labels, instance ids and dense depth of one camera.

Surfaces carry procedural value-noise textures anchored in world coordinates (in the moving object's own
coordinates for vehicles and people), so both cameras of the pair see the same pattern on a surface and
stereo matching works. Octaves finer than about two pixels at the hit's distance are faded out (a cheap
mip-mapping) so far surfaces do not alias differently in the two views. Shading is Lambertian (view
independent, again for stereo) under a fixed sun.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from depthseg.synth.raycast import CameraGrid, Hits, cast, hit_normals
from depthseg.synth.rig import SensorRig
from depthseg.synth.scene import ASPHALT, GRASS, INSTANCE_CLASSES, ROAD, SKY, TERRAIN, Scene

MAX_DEPTH = 250.0  # metres; the farthest depth written (KITTI PNGs encode up to 255.99 m)
SUN = np.array([0.35, 0.45, 0.82], dtype=np.float32) / np.linalg.norm([0.35, 0.45, 0.82])
TEXTURE_SIZE = 256
OCTAVES = (0.004, 0.012, 0.05, 0.2, 0.8)  # metres per texel
_FEATURE_TEXELS = 2.5  # blob size of the noise texture, texels


def noise_texture(seed: int = 12345) -> np.ndarray:
    """``[256, 256] float32`` tileable value noise in 0..1 with blobs of about 2.5 texels."""
    rng = np.random.default_rng(seed)
    t = rng.random((TEXTURE_SIZE, TEXTURE_SIZE)).astype(np.float32)
    n = TEXTURE_SIZE
    t = cv2.GaussianBlur(np.tile(t, (3, 3)), (0, 0), 1.0)[n:2 * n, n:2 * n]  # blur with wrap-around
    t -= t.min()
    t /= t.max()
    return t


@dataclass
class CameraFrame:
    """One rendered view.

    Attributes:
        rgb: ``[H, W, 3] uint8`` colour image, RGB order.
        label: ``[H, W] uint8`` Cityscapes label ids (23 = sky).
        instance: ``[H, W] uint16`` KITTI instance encoding ``label * 256 + instance``.
        depth: ``[H, W] float32`` camera depth in metres, 0 for sky and beyond ``MAX_DEPTH``.
    """

    rgb: np.ndarray
    label: np.ndarray
    instance: np.ndarray
    depth: np.ndarray


class CameraRenderer:
    """Renders one camera of the rig over a scene; the ray grid is built once.

    Args:
        rig: the sensor rig.
        camera: 2 (left) or 3 (right).
    """

    def __init__(self, rig: SensorRig, camera: int) -> None:
        self.rig = rig
        self.camera = camera
        self.grid = CameraGrid(rig.pixel_rays(camera), rig.projection(camera)[:, :3])
        self.centre = rig.camera_centre(camera)
        self.focal = float(rig.calib.P2[0, 0])
        self.texture = noise_texture()
        height = self.grid.shape[0]
        # sky: darker blue at the top, paler at the horizon (rows below it are never sky in practice)
        ramp = np.linspace(0.0, 1.0, height, dtype=np.float32)[:, None, None]
        sky = (np.array([0.45, 0.62, 0.85]) * (1 - ramp) + np.array([0.78, 0.84, 0.90]) * ramp) * 255.0
        self.sky = sky.astype(np.float32)
        self.inv_ray_norm = (1.0 / np.sqrt(self.grid.d2)).astype(np.float32)

    def render(self, scene: Scene, time_s: float) -> CameraFrame:
        """Render the scene at ``time_s`` seconds into the drive."""
        prims = scene.prims
        params = prims.at(time_s)
        origin = scene.velo_position(time_s, self.rig.velo_height) + self.centre
        hits = cast(self.grid, origin, prims, params, scene.street.road_half, max_t=MAX_DEPTH * 1.5)
        return self.shade(hits, scene, params, origin, time_s)

    def shade(self, hits: Hits, scene: Scene, params: np.ndarray, origin: np.ndarray,
              time_s: float) -> CameraFrame:
        """Turn hits into the colour image, labels, instances and depth."""
        prims = scene.prims
        n = len(prims)
        valid = (hits.pid >= 0) & (hits.t <= MAX_DEPTH)
        pid = np.where(valid, hits.pid, n + 2)
        # per-primitive tables with the road, the terrain and the sky appended
        label = np.concatenate([prims.label, [ROAD, TERRAIN, SKY]]).astype(np.uint8)
        inst = np.concatenate([prims.instance, [0, 0, 0]]).astype(np.uint16)
        code = label.astype(np.uint16) * 256 + np.where(np.isin(label, INSTANCE_CLASSES), inst, 0).astype(np.uint16)
        albedo = np.concatenate([prims.albedo, [ASPHALT[0], GRASS[0], (0, 0, 0)]]).astype(np.float32)
        contrast = np.concatenate([prims.contrast, [ASPHALT[1], GRASS[1], 0]]).astype(np.float32)
        shift = np.concatenate([prims.speed * time_s, [0, 0, 0]]).astype(np.float32)
        offset = (np.arange(n + 3) % 97).astype(np.float32) * np.float32(1.37)  # decorrelates textures
        lab = label[pid]
        instance = code[pid]

        points, normals = hit_normals(hits, self.grid, origin, params)
        points[0] -= shift[pid]  # texture moves with the object
        face = hits.face
        # texture plane: the two world axes spanning the face (by the dominant normal axis for curved faces)
        axis = face // 2
        curved = face >= 6
        axis[curved] = np.argmax(np.abs(normals[:, curved]), axis=0)
        a = np.where(axis == 0, points[1], points[0])
        b = np.where(axis == 2, points[1], points[2])
        a = a + offset[pid]
        t = np.where(valid, hits.t, MAX_DEPTH).astype(np.float32)
        view = np.abs(np.einsum("khw,khw->hw", normals, self.grid.d))
        view *= self.inv_ray_norm
        # pixels per metre on the surface (the inverse footprint), for fading out octaves finer than a pixel
        per_metre = np.maximum(view, 0.35) * np.float32(self.focal) / t
        extent = max(float(np.abs(a).max()), float(np.abs(b).max()))
        tex = np.zeros_like(t)
        wsum = np.zeros_like(t)
        w = np.empty_like(t)
        size = np.float32(TEXTURE_SIZE)
        for i, cell in enumerate(OCTAVES):
            np.multiply(per_metre, np.float32(_FEATURE_TEXELS * cell), out=w)
            w -= 1.0
            np.clip(w, 0.0, 1.0, out=w)
            rows = np.flatnonzero(w.any(axis=1))
            if not rows.size:
                continue
            band = slice(rows[0], rows[-1] + 1)  # fine octaves reach only the near surfaces: sample their rows
            mx = a[band] * np.float32(1.0 / cell) + np.float32(57.0 * i)
            my = b[band] * np.float32(1.0 / cell) + np.float32(31.0 * i)
            if extent / cell + 60.0 * i > 30000:  # remap keeps coordinates as 16-bit integers: wrap first
                np.mod(mx, size, out=mx)
                np.mod(my, size, out=my)
            sample = cv2.remap(self.texture, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            sample -= 0.5
            sample *= w[band]
            tex[band] += sample
            wsum[band] += w[band]
        tex /= np.maximum(np.sqrt(wsum), 1.0)
        light = 0.62 + 0.38 * np.maximum(np.einsum("khw,k->hw", normals, SUN), 0.0)
        gain = (1.0 + 2.0 * contrast[pid] * tex) * light * 255.0
        rgb = albedo[pid]
        rgb *= gain[..., None]
        sky = pid == n + 2
        rgb[sky] = np.broadcast_to(self.sky, rgb.shape)[sky]
        rgb += 0.5
        rgb = np.clip(rgb, 0, 255, out=rgb).astype(np.uint8)
        depth = np.where(valid, hits.t, 0).astype(np.float32)
        return CameraFrame(rgb, lab, instance, depth)
