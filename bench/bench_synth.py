"""Benchmark of ``depthseg synth``: seconds a frame at a given size, everything included (rendering both
cameras, the lidar scan, the depth-completion maps and ground truth, KITTI files written to disk).

usage: python bench/bench_synth.py [--size 1242x375] [--frames 20] [--drives 1] [--repeats 3]

Prints the median seconds a frame over the repeats and the frames a second, by the wall clock and by the CPU
time the process used (on a busy machine the wall clock also counts other processes' turns).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import _machine  # noqa: E402

from depthseg.cli.synth import parse_size  # noqa: E402
from depthseg.synth.world import SynthOptions, synthesize  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", default="1242x375")
    p.add_argument("--frames", type=int, default=20, help="frames per drive (default 20)")
    p.add_argument("--drives", type=int, default=1)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    _machine.add_arguments(p)
    args = p.parse_args()
    _machine.start(args, "bench_synth")
    size = parse_size(args.size)
    per_frame, cpu_per_frame = [], []
    for r in range(args.repeats):
        tmp = Path(tempfile.mkdtemp(prefix="bench_synth_"))
        try:
            opts = SynthOptions(out=tmp / "world", drives=args.drives, frames_per_drive=args.frames,
                                seed=args.seed + r, size=size)
            t0, c0 = time.perf_counter(), time.process_time()
            synthesize(opts)
            elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        frames = args.drives * args.frames  # published frames (the few semantics-only frames ride free)
        per_frame.append(elapsed / frames)
        cpu_per_frame.append(cpu / frames)
        print(f"run {r + 1}: {frames} frames in {elapsed:.2f} s ({elapsed / frames:.3f} s/frame, CPU "
              f"{cpu / frames:.3f} s/frame)")
    median, cpu = statistics.median(per_frame), statistics.median(cpu_per_frame)
    print(f"size {size[0]}x{size[1]}: median {median:.3f} s/frame, {1.0 / median:.2f} frames/s; CPU {cpu:.3f} "
          f"s/frame, {1.0 / cpu:.2f} frames/s; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
