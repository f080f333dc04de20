"""SCADC forward time at 1216x352, batch 1, fp32 on CPU, against a torchvision ResNet-50 forward in the same run.

    python bench/bench_scadc.py [--runs 5] [--threads 2] [--size 1216x352]

Three forwards are timed, interleaved call by call so that load from other processes hits them alike: the
official form (``build_scadc()`` in eval mode: the released architecture, unfused), the fast form
(``model.optimize_for_inference()``: BN folded, heads collapsed, channels_last) and ``torchvision.models.resnet50``
(random weights, 3 input channels, same H x W). It prints each median and the ratios to ResNet-50 (the target:
fast <= 2.0x; the official code takes about 3.5x). On a machine shared with other work, trust the ratios more than
the milliseconds. Then each model's peak memory of one forward is measured in a fresh process (peak resident set
size minus the resident size just before the forward). The two SCADC forms are checked to agree first.

Each model's floating-point operations a forward are counted (``torch.utils.flop_counter.FlopCounterMode``:
convolutions, transposed ones included, and matrix products; 2 per multiply-add) and its time is also given as
GFLOP/s: the ratio of the FLOPs is the time ratio a form would have at ResNet-50's own FLOP rate, the floor that
faster kernels, not fewer operations, would have to beat.

Each model's minor page faults and system CPU seconds a forward are printed too: glibc hands every buffer above
32 MB (SCADC's full-resolution activations: 55 MB at 32 channels, 110 MB at 64) straight from the kernel and gives
it back when freed, so each such buffer is faulted in anew at every forward; ResNet-50's activations are smaller.
``--keep-memory`` reruns the bench with glibc keeping freed memory for reuse (``MALLOC_MMAP_MAX_=0``,
``MALLOC_TRIM_THRESHOLD_``), as a caching allocator (jemalloc, tcmalloc) would: the faults then vanish.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import _machine  # noqa: E402

from depthseg.geometry.image_size import SIZE_HELP, parse_size  # noqa: E402
from scadc import build_scadc  # noqa: E402

MODELS = ("official", "fast", "resnet50")


def _inputs(H: int, W: int) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(0)
    stereo = 3 + 60 * torch.rand(1, 1, H, W, generator=g)
    lidar = 3 + 60 * torch.rand(1, 1, H, W, generator=g)
    sparse = torch.where(torch.rand(1, 1, H, W, generator=g) < 0.05, lidar, torch.zeros(()))
    sparse[..., : H // 3, :] = 0
    return stereo, lidar, sparse


def _build(name: str, H: int, W: int):
    """(callable, its input tuple) for one model."""
    if name == "resnet50":
        import torchvision

        net = torchvision.models.resnet50(weights=None).eval()
        return net, (torch.rand(1, 3, H, W),)
    torch.manual_seed(0)
    net = build_scadc().eval()
    if name == "fast":
        net = net.optimize_for_inference()
    return net, _inputs(H, W)


def gflops(net, x: tuple[torch.Tensor, ...]) -> float:
    """Floating-point operations of one forward, in GFLOP (FlopCounterMode: 2 per multiply-add)."""
    from torch.utils.flop_counter import FlopCounterMode

    with torch.inference_mode(), FlopCounterMode(display=False) as counter:
        net(*x)
    return counter.get_total_flops() / 1e9


def _rss_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def peak_memory(name: str, H: int, W: int, threads: int) -> float:
    """MiB: peak resident set of one forward in this (fresh) process minus the resident set before it."""
    torch.set_num_threads(threads)
    net, x = _build(name, H, W)
    with torch.inference_mode():
        before = _rss_mib()
        net(*x)
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 - before


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--size", default="1216x352", help=f"input size, {SIZE_HELP}")
    ap.add_argument("--memory-of", choices=MODELS, help=argparse.SUPPRESS)  # internal: the child process
    ap.add_argument("--keep-memory", action="store_true",
                    help="run with glibc keeping freed memory (MALLOC_MMAP_MAX_=0, MALLOC_TRIM_THRESHOLD_)")
    _machine.add_arguments(ap)
    args = ap.parse_args()
    if args.keep_memory and os.environ.get("MALLOC_MMAP_MAX_") != "0":  # glibc reads them when the process starts
        env = dict(os.environ, MALLOC_MMAP_MAX_="0", MALLOC_TRIM_THRESHOLD_=str(2**40))
        os.execve(sys.executable, [sys.executable, *sys.argv], env)
    H, W = parse_size(args.size).hw
    if args.memory_of:
        print(json.dumps({"peak_mib": peak_memory(args.memory_of, H, W, args.threads)}))
        return

    torch.set_num_threads(args.threads)
    _machine.start(args, "bench_scadc")
    nets = {name: _build(name, H, W) for name in MODELS}
    with torch.inference_mode():
        a = nets["official"][0](*nets["official"][1])
        b = nets["fast"][0](*nets["fast"][1])
        err = float((a.depth - b.depth).abs().max() / a.depth.abs().max())
        times: dict[str, list[float]] = {name: [] for name in MODELS}
        faults: dict[str, list[tuple[int, float]]] = {name: [] for name in MODELS}
        for net, x in nets.values():  # warm-up
            net(*x)
        for _ in range(args.runs):
            for name, (net, x) in nets.items():
                r0 = resource.getrusage(resource.RUSAGE_SELF)
                t0 = time.perf_counter()
                net(*x)
                times[name].append(time.perf_counter() - t0)
                r1 = resource.getrusage(resource.RUSAGE_SELF)
                faults[name].append((r1.ru_minflt - r0.ru_minflt, r1.ru_stime - r0.ru_stime))
    med = {name: statistics.median(v) for name, v in times.items()}
    print(f"SCADC vs ResNet-50 forward, {W}x{H}, batch 1, fp32, {args.threads} threads, median of {args.runs}, "
          f"torch {torch.__version__}")
    print(f"fast form agrees with the official form: max relative difference {err:.1e}")
    flops = {name: gflops(net, x) for name, (net, x) in nets.items()}
    for name in MODELS:
        ratio = med[name] / med["resnet50"]
        print(f"  {name:9s} {1000 * med[name]:8.0f} ms   {ratio:4.2f}x ResNet-50   {flops[name]:6.1f} GFLOP "
              f"({flops[name] / flops['resnet50']:4.2f}x ResNet-50's)   {flops[name] / med[name]:5.1f} GFLOP/s")
    memory = "glibc keeping freed memory (--keep-memory)" if os.environ.get("MALLOC_MMAP_MAX_") == "0" else \
        "glibc's defaults"
    print(f"page faults a forward, {memory} (median):")
    for name in MODELS:
        print(f"  {name:9s} {statistics.median(f for f, _ in faults[name]):8.0f} minor faults, "
              f"{statistics.median(s for _, s in faults[name]):5.2f} s of system CPU time")
    print("peak memory of one forward (fresh process, peak RSS minus RSS before):")
    for name in MODELS:
        res = subprocess.run([sys.executable, __file__, "--memory-of", name, "--size", args.size,
                              "--threads", str(args.threads)], capture_output=True, text=True, check=True)
        print(f"  {name:9s} {json.loads(res.stdout)['peak_mib']:8.0f} MiB")


if __name__ == "__main__":
    main()
