"""Milliseconds a frame of the depth sources on the real KITTI 2015 pair 000046_10 (1242x375).

Prints SGBM (3-way and full 8-path modes, and their ratio) beside the 200 ms target, with D1-all (KITTI stereo
devkit's way and with holes as outliers; preFilterCap 15 and 63) and, when
``depthseg.depth.ipbasic`` is importable, IP-Basic fill_in_fast / fill_in_multiscale beside the original's
17.9 / 58.3 ms. Run from the repository root: ``python bench/bench_depth_sources.py [--repeats N] [--threads T]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import _machine  # noqa: E402

from depthseg.depth.devkit import d1_all, fill_disparity  # noqa: E402
from depthseg.depth.stereo import SGBMParams, compute_disparity  # noqa: E402
from depthseg.geometry.projection import project_velodyne  # noqa: E402
from depthseg.io.calibration import read_raw_calib  # noqa: E402
from depthseg.io.depth_png import read_disparity_png  # noqa: E402
from depthseg.io.images import read_rgb  # noqa: E402
from depthseg.io.velodyne import read_velodyne_bin  # noqa: E402

SAMPLES = Path(os.environ.get("DEPTHSEG_KITTI_SAMPLES",
                              Path(__file__).resolve().parents[1].parent / "shared" / "kitti_samples"))
TARGET_MS = 200.0
IPBASIC_REF_MS = {"fast": 17.9, "multiscale": 58.3}


CPU_MS: dict[int, float] = {}  # id(fn) -> median CPU ms of the last median_ms call (all threads together)


def median_ms(fn, repeats: int) -> float:
    """Median wall-clock ms of ``fn`` over ``repeats`` calls after one warm-up; CPU ms go to CPU_MS.

    On a shared machine the wall time grows with other load; the CPU time (summed over threads) does not,
    so both are printed.
    """
    fn()  # warm-up
    times, cpu = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1000)
        cpu.append((time.process_time() - c0) * 1000)
    CPU_MS[id(fn)] = statistics.median(cpu)
    return statistics.median(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2, help="OpenCV threads (default 2, the target's cores)")
    _machine.add_arguments(ap)
    args = ap.parse_args()
    cv2.setNumThreads(args.threads)
    root = SAMPLES / "stereo2015" / "training"
    if not root.is_dir():
        print(f"bench_depth_sources: skipped, KITTI samples not found at {root} (set DEPTHSEG_KITTI_SAMPLES)")
        return 0
    _machine.start(args, "bench_depth_sources", note=f"{cv2.getNumThreads()} OpenCV threads")
    left, right = read_rgb(root / "image_2/000046_10.png"), read_rgb(root / "image_3/000046_10.png")
    gt = read_disparity_png(root / "disp_occ_0/000046_10.png")
    h, w = left.shape[:2]
    print(f"frame 000046_10, {w}x{h}, {args.threads} OpenCV threads, median of {args.repeats}")
    ms = {}
    for mode in ("3way", "hh"):
        p = SGBMParams(mode=mode)
        fn = lambda p=p: compute_disparity(left, right, p)  # noqa: E731
        ms[mode] = median_ms(fn, args.repeats)
        disp = compute_disparity(left, right, p)
        verdict = "meets" if ms[mode] <= TARGET_MS else "misses"
        print(f"sgbm mode={mode:<5} {ms[mode]:7.1f} ms wall, {CPU_MS[id(fn)]:6.1f} ms CPU "
              f"(target {TARGET_MS:.0f} ms: {verdict})  D1-all {100 * d1_all(fill_disparity(disp), gt):.2f} % "
              f"the stereo devkit's way (holes filled), {100 * d1_all(disp, gt):.2f} % with holes as outliers")
        for cap in (0, 63):  # OpenCV's default (0, i.e. 15) and the KITTI OCV-SGBM entry's 63 (the shipped value)
            d = compute_disparity(left, right, SGBMParams(mode=mode, pre_filter_cap=cap))
            print(f"    preFilterCap={cap:<2}: D1-all {100 * d1_all(fill_disparity(d), gt):.2f} % devkit way, "
                  f"{100 * d1_all(d, gt):.2f} % holes as outliers, {100 * (d > 0).mean():.1f} % of pixels matched")
    print(f"full 8-path / 3-way wall-time ratio: {ms['hh'] / ms['3way']:.2f}x")
    filled = median_ms(lambda: compute_disparity(left, right, SGBMParams(fill="background")), args.repeats)
    print(f"sgbm mode=3way fill=background {filled:.1f} ms")
    try:
        from depthseg.depth.ipbasic import fill_in_fast, fill_in_multiscale
    except ImportError:
        print("ipbasic: depthseg.depth.ipbasic not importable, skipped")
        return 0
    # the real scan of raw 2011_09_26 drive 0001 frame 5, projected into the left camera (1242x375)
    date = SAMPLES / "raw" / "2011_09_26"
    calib = read_raw_calib(date)
    points = read_velodyne_bin(date / "2011_09_26_drive_0001_sync/velodyne_points/data/0000000005.bin")
    sparse = project_velodyne(points, calib, calib.image_size, camera=2).astype(np.float32)
    print(f"ipbasic input: real lidar scan, {int((sparse > 0).sum())} pixels with a return")
    for name, fn in (("fast", lambda: fill_in_fast(sparse, extrapolate=True, blur_type="gaussian")),
                     ("multiscale", lambda: fill_in_multiscale(sparse))):
        t = median_ms(fn, args.repeats)
        print(f"ipbasic {name:<10} {t:7.1f} ms  (original {IPBASIC_REF_MS[name]} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
