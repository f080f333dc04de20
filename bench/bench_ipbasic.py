"""Milliseconds a frame for IP-Basic (``depthseg.depth.ipbasic``) at 1242x375, beside the original's figures.

    python bench/bench_ipbasic.py [--runs 30] [--threads N]

For each of the six settings of the reference file it prints the median over ``--runs`` calls of
``depthseg.depth.ipbasic`` and of a baseline measured in the same run, interleaved call by call so that load
from other processes hits both alike: the baseline follows the original code's structure step by step (Python
loops over columns for the extension to the top and the top masks, boolean-index assignments, in-place updates of
a copy of the input). Their ratio is the figure to trust on a noisy machine; the original's own timings (17.9 ms
``fast``, paper setting; 58.3 ms ``multiscale``, bilateral; median of 20 on 2 cores) were taken on another day.

The input is the reference map of ``../shared/ip_basic_refs`` when present (``DEPTHSEG_IP_BASIC_REFS`` overrides
the folder), otherwise a synthetic map like it (64 scan lines, about 5 % valid pixels). Every output is checked
against the baseline, and against the reference outputs when present, before timing.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import _machine  # noqa: E402

from depthseg.depth import ipbasic  # noqa: E402

REFS = Path(os.environ.get("DEPTHSEG_IP_BASIC_REFS", REPO.parent / "shared" / "ip_basic_refs"))
REF_FILE = REFS / "ip_basic_ref_1242x375.npz"

# key: (function name, extrapolate, blur_type, the original's measured ms or None)
SETTINGS = {
    "fast_gaussian_extrap": ("fast", True, "gaussian", 17.9),
    "fast_bilateral_no-extrap": ("fast", False, "bilateral", None),
    "fast_gaussian_no-extrap": ("fast", False, "gaussian", None),
    "fast_bilateral_extrap": ("fast", True, "bilateral", None),
    "multiscale_bilateral_no-extrap": ("multiscale", False, "bilateral", 58.3),
    "multiscale_gaussian_extrap": ("multiscale", True, "gaussian", None),
}


# ---- baseline: the original's structure, loops and all ----------------------------------------------------------


def baseline_fast(depth_map, max_depth=100.0, extrapolate=False, blur_type="bilateral"):
    d = depth_map.copy()
    valid = d > 0.1
    d[valid] = max_depth - d[valid]
    d = cv2.dilate(d, ipbasic.DIAMOND_KERNEL_5)
    d = cv2.morphologyEx(d, cv2.MORPH_CLOSE, ipbasic.FULL_KERNEL_5)
    empty = d < 0.1
    dilated = cv2.dilate(d, ipbasic.FULL_KERNEL_7)
    d[empty] = dilated[empty]
    if extrapolate:
        tops = np.argmax(d > 0.1, axis=0)
        values = d[tops, range(d.shape[1])]
        for col in range(d.shape[1]):
            d[0 : tops[col], col] = values[col]
        empty = d < 0.1
        dilated = cv2.dilate(d, ipbasic.FULL_KERNEL_31)
        d[empty] = dilated[empty]
    d = cv2.medianBlur(d, 5)
    if blur_type == "bilateral":
        d = cv2.bilateralFilter(d, 5, 1.5, 2.0)
    elif blur_type == "gaussian":
        valid = d > 0.1
        blurred = cv2.GaussianBlur(d, (5, 5), 0)
        d[valid] = blurred[valid]
    valid = d > 0.1
    d[valid] = max_depth - d[valid]
    return d


def baseline_multiscale(depth_map, max_depth=100.0, extrapolate=False, blur_type="bilateral"):
    d_in = np.float32(depth_map)
    near = (d_in > 0.1) & (d_in <= 15.0)
    med = (d_in > 15.0) & (d_in <= 30.0)
    far = d_in > 30.0
    s1 = d_in.copy()
    valid = s1 > 0.1
    s1[valid] = max_depth - s1[valid]
    s2 = s1.copy()
    for mask, kernel in (
        (far, ipbasic.CROSS_KERNEL_3),
        (med, ipbasic.CROSS_KERNEL_5),
        (near, ipbasic.CROSS_KERNEL_7),
    ):
        dilated = cv2.dilate(np.multiply(s1, mask), kernel)
        hit = dilated > 0.1
        s2[hit] = dilated[hit]
    s3 = cv2.morphologyEx(s2, cv2.MORPH_CLOSE, ipbasic.FULL_KERNEL_5)
    s4 = s3.copy()
    blurred = cv2.medianBlur(s3, 5)
    valid = s3 > 0.1
    s4[valid] = blurred[valid]
    top_mask = np.ones(s4.shape, bool)
    for col in range(s4.shape[1]):
        top_mask[0 : np.argmax(s4[:, col] > 0.1), col] = False
    empty = ~(s4 > 0.1) & top_mask
    dilated = cv2.dilate(s4, ipbasic.FULL_KERNEL_9)
    s5 = s4.copy()
    s5[empty] = dilated[empty]
    s6 = s5.copy()
    top_mask = np.ones(s5.shape, bool)
    tops = np.argmax(s5 > 0.1, axis=0)
    values = s5[tops, range(s5.shape[1])]
    for col in range(s5.shape[1]):
        if extrapolate:
            s6[0 : tops[col], col] = values[col]
        else:
            top_mask[0 : tops[col], col] = False
    s7 = s6.copy()
    for _ in range(6):
        empty = (s7 < 0.1) & top_mask
        dilated = cv2.dilate(s7, ipbasic.FULL_KERNEL_5)
        s7[empty] = dilated[empty]
    blurred = cv2.medianBlur(s7, 5)
    valid = (s7 > 0.1) & top_mask
    s7[valid] = blurred[valid]
    if blur_type == "gaussian":
        blurred = cv2.GaussianBlur(s7, (5, 5), 0)
        valid = (s7 > 0.1) & top_mask
        s7[valid] = blurred[valid]
    elif blur_type == "bilateral":
        blurred = cv2.bilateralFilter(s7, 5, 0.5, 2.0)
        s7[valid] = blurred[valid]
    out = s7.copy()
    valid = out > 0.1
    out[valid] = max_depth - out[valid]
    return out


# ---- harness ----------------------------------------------------------------------------------------------------


def synthetic_map(height: int = 375, width: int = 1242, seed: int = 0) -> np.ndarray:
    """``[H, W] float32`` metres: 64 scan lines over the lower 60 % of the image, about 5 % of pixels valid."""
    rng = np.random.default_rng(seed)
    depth = np.zeros((height, width), np.float32)
    rows = np.linspace(int(0.4 * height), height - 1, 64).astype(int)
    for row in rows:
        cols = np.flatnonzero(rng.random(width) < 0.3)
        depth[row, cols] = 4.0 + 76.0 * ((height - row) / (0.6 * height)) ** 2 + rng.normal(0, 0.2, cols.size)
    return depth


def ours(name, depth, extrapolate, blur):
    if name == "fast":
        return ipbasic.fill_in_fast(depth, extrapolate=extrapolate, blur_type=blur)
    return ipbasic.fill_in_multiscale(depth, extrapolate=extrapolate, blur_type=blur)[0]


def baseline(name, depth, extrapolate, blur):
    fn = baseline_fast if name == "fast" else baseline_multiscale
    return fn(depth, extrapolate=extrapolate, blur_type=blur)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=30, help="timed calls per setting and implementation (>= 20)")
    parser.add_argument("--threads", type=int, default=None, help="cv2.setNumThreads (default: OpenCV's choice)")
    _machine.add_arguments(parser)
    args = parser.parse_args()
    if args.runs < 20:
        parser.error("--runs must be at least 20")
    if args.threads is not None:
        cv2.setNumThreads(args.threads)
    _machine.start(args, "bench_ipbasic", note=f"{cv2.getNumThreads()} OpenCV threads")

    refs = dict(np.load(REF_FILE)) if REF_FILE.is_file() else None
    depth = refs["input"] if refs is not None else synthetic_map()
    source = REF_FILE if refs is not None else "synthetic map (reference file not found)"
    print(f"input: {source}, {depth.shape[1]}x{depth.shape[0]}, {100 * (depth > 0).mean():.1f} % valid")
    print(f"OpenCV {cv2.__version__}, {cv2.getNumThreads()} threads, {os.cpu_count()} CPUs, {args.runs} runs")
    print()
    header = f"{'setting':32s} {'ours ms':>8s} {'baseline ms':>12s} {'speed-up':>9s} {'original ms':>12s}"
    header += "  max |ours - ref|"
    print(header)
    print("-" * len(header))
    for key, (name, extrapolate, blur, original_ms) in SETTINGS.items():
        out = ours(name, depth, extrapolate, blur)
        base_out = baseline(name, depth, extrapolate, blur)
        if np.abs(out - base_out).max() > 1e-4:
            raise SystemExit(f"{key}: ours and the baseline disagree by {np.abs(out - base_out).max()} m")
        diff = f"{np.abs(out - refs[key]).max():.3g} m" if refs is not None else "-"
        t_ours, t_base = [], []
        for _ in range(args.runs):
            start = time.perf_counter()
            ours(name, depth, extrapolate, blur)
            t_ours.append(time.perf_counter() - start)
            start = time.perf_counter()
            baseline(name, depth, extrapolate, blur)
            t_base.append(time.perf_counter() - start)
        ms_ours, ms_base = 1e3 * np.median(t_ours), 1e3 * np.median(t_base)
        original = f"{original_ms:.1f}" if original_ms is not None else "-"
        print(f"{key:32s} {ms_ours:8.2f} {ms_base:12.2f} {ms_base / ms_ours:8.2f}x {original:>12s}  {diff}")


if __name__ == "__main__":
    main()
