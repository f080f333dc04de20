"""Milliseconds a frame for the depth encodings (``depthseg.encodings``) at 1242x375 on one core.

    python bench/bench_encodings.py [--runs 20]

Target: HHA at most 100 ms (the popular Python port, Depth2HHA-python, took 5.8 s for one 640x480 frame).
The frame is a hand-made street (a road 1.65 m below the camera, building fronts either side, boxes for cars,
1 % depth noise) with KITTI's intrinsics; timings are medians over ``--runs`` calls, with OpenCV and NumPy held
to one thread. Also timed: JET, the one-channel depth, IP-Basic hole filling of a map with holes, and the
whole :func:`depthseg.encodings.depth_input` from a dataset folder (PNG read + fill + HHA).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import _machine  # noqa: E402

from depthseg.encodings import DepthEncoding, depth_input, encode, hha  # noqa: E402
from depthseg.encodings.fill import fill_holes  # noqa: E402
from depthseg.io.depth_png import write_depth_png  # noqa: E402

W, H = 1242, 375
K = np.array([[721.5377, 0.0, 609.5593], [0.0, 721.5377, 172.854], [0.0, 0.0, 1.0]])


def street(seed: int = 0) -> np.ndarray:
    """``[H, W] float32`` metres of a hand-made street scene."""
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    with np.errstate(divide="ignore"):
        road = np.where(y > 1e-3, 1.65 / y, np.inf)
        left = np.where(x < -1e-3, -6.0 / x, np.inf)   # building fronts 6 m to the left and 8 m to the right
        right = np.where(x > 1e-3, 8.0 / x, np.inf)
    z = np.minimum(np.minimum(road, left), np.minimum(right, 80.0))
    for _ in range(6):  # cars: fronto-parallel boxes standing on the road
        cz, cx = rng.uniform(8, 40), rng.uniform(-3, 4)
        inside = (np.abs(x * cz - cx) < 0.9) & (y * cz > 1.65 - 1.5) & (y * cz < 1.65) & (z > cz)
        z = np.where(inside, cz, z)
    return (z * (1 + 0.01 * rng.standard_normal(z.shape))).astype(np.float32)


def median_ms(fn, runs: int) -> tuple[float, float]:
    """Median wall-clock and CPU milliseconds of ``fn()``. On one thread the CPU time is the figure to trust
    on a shared machine: other processes stretch the wall clock, not the CPU time the call itself uses."""
    fn()
    wall, cpu = [], []
    for _ in range(runs):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return 1000.0 * float(np.median(wall)), 1000.0 * float(np.median(cpu))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20)
    _machine.add_arguments(p)
    args = p.parse_args()
    cv2.setNumThreads(1)
    _machine.start(args, "bench_encodings", note="1 OpenCV thread")
    depth = street()
    holes = depth.copy()
    holes[np.random.default_rng(1).random(depth.shape) < 0.1] = 0.0  # 10 % holes, as a stereo map has
    holes[:60] = 0.0
    print(f"depth encodings, {W}x{H}, 1 thread, median of {args.runs} (ms; load average {os.getloadavg()[0]:.1f})")
    ms_hha = median_ms(lambda: hha(depth, K), args.runs)
    rows = [
        ("hha (driving, gravity estimate)", ms_hha),
        ("hha + network normalisation", median_ms(lambda: encode(depth, K, DepthEncoding(name="hha")), args.runs)),
        ("jet + normalisation", median_ms(lambda: encode(depth, K, DepthEncoding(name="jet")), args.runs)),
        ("depth (one channel)", median_ms(lambda: encode(depth, K, DepthEncoding(name="depth")), args.runs)),
        ("IP-Basic hole filling (10 % holes)", median_ms(lambda: fill_holes(holes), args.runs)),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "calib").mkdir()
        (root / "calib" / "f.json").write_text(json.dumps({"K": K.tolist(), "baseline": 0.54, "image_size": [W, H]}))
        write_depth_png(root / "depth" / "sgbm" / "f.png", holes)
        rows.append(("depth_input: PNG + fill + hha", median_ms(lambda: depth_input(root, "f", "sgbm", "hha"),
                                                                args.runs)))
    print(f"  {'':40s} {'wall':>8s} {'cpu':>8s}")
    for name, (wall, cpu) in rows:
        print(f"  {name:40s} {wall:8.1f} {cpu:8.1f}")
    cpu_hha = ms_hha[1]
    verdict = "ok" if cpu_hha <= 100.0 else "SLOWER THAN TARGET"
    print(f"HHA {cpu_hha:.1f} ms CPU (target <= 100 ms; Depth2HHA-python: 5800 ms at 640x480): {verdict}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
