#!/usr/bin/env python3
"""Lidar -> sparse depth projection speed at 1242x375 (target: at most 5 ms for a 120k-point scan).

Prints the median over repeated runs for depthseg's projection and, measured in the same run, for a
straightforward baseline (homogeneous float64 projection of every point, then ``np.minimum.at``), and their
ratio: the machine is shared and noisy, so compare the ratio, not the absolute figures, across runs.

    python bench/bench_projection.py [--repeats 200]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import _machine  # noqa: E402

from depthseg.geometry.projection import project_velodyne  # noqa: E402
from depthseg.io import read_raw_calib, read_velodyne_bin  # noqa: E402

SAMPLES = Path(os.environ.get("DEPTHSEG_KITTI_SAMPLES",
                              Path(__file__).resolve().parents[2] / "shared" / "kitti_samples"))
RAW_DATE = SAMPLES / "raw" / "2011_09_26"


def baseline(points: np.ndarray, calib, size: tuple[int, int]) -> np.ndarray:
    """The textbook version: every point through the 3x4 matrix in float64, then a scatter-min."""
    w, h = size
    pts = points[points[:, 0] >= 0].astype(np.float64)
    pts[:, 3] = 1.0
    uvw = pts @ calib.velo_to_image(2).T
    uvw = uvw[uvw[:, 2] > 0]
    u = np.floor(uvw[:, 0] / uvw[:, 2] + 0.5).astype(np.int64) - 1
    v = np.floor(uvw[:, 1] / uvw[:, 2] + 0.5).astype(np.int64) - 1
    ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    out = np.full(h * w, np.inf)
    np.minimum.at(out, v[ok] * w + u[ok], uvw[ok, 2])
    out[np.isinf(out)] = 0
    return out.reshape(h, w).astype(np.float32)


def median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    _machine.add_arguments(parser)
    args = parser.parse_args()
    if not RAW_DATE.is_dir():
        print(f"bench_projection: skipped, real KITTI samples not found at {SAMPLES} (set DEPTHSEG_KITTI_SAMPLES)")
        return
    _machine.start(args, "bench_projection")
    calib = read_raw_calib(RAW_DATE)
    points = read_velodyne_bin(RAW_DATE / "2011_09_26_drive_0001_sync/velodyne_points/data/0000000005.bin")
    size = calib.image_size
    ours = project_velodyne(points, calib, size)
    ref = baseline(points, calib, size)
    assert np.array_equal(ours > 0, ref > 0) and np.allclose(ours, ref, atol=1e-4), "implementations disagree"
    for fn in (lambda: project_velodyne(points, calib, size), lambda: baseline(points, calib, size)):
        median_ms(fn, 20)  # warm up
    t_ours = median_ms(lambda: project_velodyne(points, calib, size), args.repeats)
    t_base = median_ms(lambda: baseline(points, calib, size), args.repeats)
    print(f"scan: {points.shape[0]} points -> {int((ours > 0).sum())} pixels of {size[0]}x{size[1]}")
    print(f"depthseg project_velodyne : {t_ours:7.2f} ms (median of {args.repeats}; target <= 5 ms)")
    print(f"baseline (float64 + minimum.at): {t_base:7.2f} ms")
    print(f"speed-up over baseline     : {t_base / t_ours:7.2f}x")


if __name__ == "__main__":
    main()
