"""A tiny hand-written dataset in the layout (image_2, semantic, calib, depth/sgbm, depth/ipbasic, velodyne_raw,
dense, splits) for segmentation tests."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from depthseg.io.depth_png import write_depth_png

TINY_W, TINY_H = 96, 48
TINY_K = np.array([[80.0, 0.0, 48.0], [0.0, 80.0, 16.0], [0.0, 0.0, 1.0]])


def make_tiny_layout(root: Path, n_train: int = 3, n_val: int = 2, seed: int = 0) -> Path:
    """Frames whose label is the road (0) below row 24 and building (2) above, sky (10) in the top rows; the
    image is coloured by class with noise; depth a road plane 1.6 m below the camera and a wall at 20 m."""
    rng = np.random.default_rng(seed)
    for sub in ("image_2", "semantic", "calib", "splits", "depth/sgbm", "depth/ipbasic", "velodyne_raw", "dense"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    v = np.arange(TINY_H)[:, None]
    label = np.where(v >= 24, 0, np.where(v >= 6, 2, 10)).astype(np.uint8) * np.ones((1, TINY_W), np.uint8)
    label[:, :3] = 255
    with np.errstate(divide="ignore"):
        depth = np.where(v > TINY_K[1, 2], 1.6 * TINY_K[1, 1] / (v - TINY_K[1, 2]), 20.0)
    depth = np.minimum(depth, 20.0).astype(np.float32) * np.ones((1, TINY_W), np.float32)
    colours = {0: (90, 90, 90), 2: (120, 80, 60), 10: (150, 200, 250), 255: (0, 0, 0)}
    ids = [f"{i:06d}_10" for i in range(n_train + n_val)]
    for frame_id in ids:
        rgb = np.zeros((TINY_H, TINY_W, 3), np.uint8)
        for c, colour in colours.items():
            rgb[label == c] = colour
        rgb = np.clip(rgb + rng.normal(0, 8, rgb.shape), 0, 255).astype(np.uint8)
        cv2.imwrite(str(root / "image_2" / f"{frame_id}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(root / "semantic" / f"{frame_id}.png"), label)
        d = depth.copy()
        d[rng.random(d.shape) < 0.05] = 0.0  # holes
        write_depth_png(root / "depth" / "sgbm" / f"{frame_id}.png", d)
        write_depth_png(root / "depth" / "ipbasic" / f"{frame_id}.png", depth)
        write_depth_png(root / "dense" / f"{frame_id}.png", depth)
        sparse = np.zeros_like(depth)
        sparse[26::3, ::2] = depth[26::3, ::2]  # lidar-like rows in the lower part
        write_depth_png(root / "velodyne_raw" / f"{frame_id}.png", sparse)
        (root / "calib" / f"{frame_id}.json").write_text(json.dumps(
            {"K": TINY_K.tolist(), "baseline": 0.54, "image_size": [TINY_W, TINY_H]}))
    (root / "splits" / "train.txt").write_text("".join(f"{i}\n" for i in ids[:n_train]))
    (root / "splits" / "val.txt").write_text("".join(f"{i}\n" for i in ids[n_train:]))
    return root
