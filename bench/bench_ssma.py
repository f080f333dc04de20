"""CPU cost of the SSMA segmenter and AdapNet++ (``ssma``) against a torchvision ResNet-50 measured in the same run.

    python bench/bench_ssma.py [--runs 5] [--threads 2] [--quick]

fp32, batch 1, ``torch.inference_mode``. Each model is timed as :meth:`optimize_for_inference` leaves it (BatchNorm
folded, channels-last); the full-size SSMA also as built (``eager``). The baseline is torchvision's ResNet-50
(``resnet50()``, eval) at 352x1216, once as it comes (NCHW) and once channels-last. Every run times each model
once, interleaved, so that load from other processes hits all alike; the table gives the median (and minimum) over
``--runs`` and the ratio of medians to each baseline. On a shared machine the ratios are the figures to trust.

Also printed: parameters, FLOPs of one forward (``torch.utils.flop_counter``, counted on the meta device: 2 per
multiply-add, convolutions and matrix products only) and the peak resident memory of a forward in a fresh process
(its increase over the built model's resident size in brackets). ``--quick`` times only SSMA and the baseline.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch
import torchvision
from torch.utils.flop_counter import FlopCounterMode

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import ssma  # noqa: E402

SIZE = (384, 768)
BASELINE_SIZE = (352, 1216)
TARGET = 2.7

# name -> (builder, kwargs); SSMA models take (rgb, depth)
MODELS = {
    "ssma-r50": (ssma.ssma, {}),
    "adapnet-r50": (ssma.adapnet_pp, {}),
    "ssma-r34": (ssma.ssma, {"backbone": "resnet34"}),
    "ssma-r18": (ssma.ssma, {"backbone": "resnet18"}),
    "ssma-r18-w0.5": (ssma.ssma, {"backbone": "resnet18", "width": 0.5}),
    "adapnet-r18": (ssma.adapnet_pp, {"backbone": "resnet18"}),
}


def build(name: str, device: str = "cpu") -> tuple[torch.nn.Module, tuple[torch.Tensor, ...]]:
    """Model ``name`` (eval) and its inputs; ``resnet50`` is the baseline (352x1216)."""
    with torch.device(device):
        if name == "resnet50":
            return torchvision.models.resnet50().eval(), (torch.randn(1, 3, *BASELINE_SIZE),)
        builder, kwargs = MODELS[name]
        model = builder(num_classes=19, **kwargs).eval()
        x = torch.randn(1, 3, *SIZE)
        return model, ((x, x.clone()) if builder is ssma.ssma else (x,))


def flops(name: str) -> float:
    model, inputs = build(name, "meta")
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        model(*inputs)
    return counter.get_total_flops()


def memory_child(name: str) -> None:
    """In a fresh process: print the peak resident memory of one optimised forward (bytes, JSON)."""
    torch.set_num_threads(2)
    model, inputs = build(name)
    if name != "resnet50":
        model = model.optimize_for_inference()
    before = _rss_bytes()
    with torch.inference_mode():
        model(*inputs)
    print(json.dumps({"peak": _status_bytes("VmHWM"), "before": before}))


def _rss_bytes() -> int:
    return _status_bytes("VmRSS")


def _status_bytes(key: str) -> int:
    """``VmRSS`` (resident now) or ``VmHWM`` (its peak; unlike ``ru_maxrss`` not inherited from the parent)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    raise RuntimeError(f"no {key} in /proc/self/status")


def peak_memory(name: str) -> tuple[float, float]:
    out = subprocess.run([sys.executable, __file__, "--memory-child", name], capture_output=True, text=True,
                         check=True)
    m = json.loads(out.stdout.strip().splitlines()[-1])
    return m["peak"] / 2**20, (m["peak"] - m["before"]) / 2**20


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--quick", action="store_true", help="time only SSMA-R50 and the baseline")
    p.add_argument("--memory-child", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.memory_child:
        memory_child(args.memory_child)
        return 0
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    names = ["ssma-r50"] if args.quick else list(MODELS)

    timed: dict[str, tuple[torch.nn.Module, tuple[torch.Tensor, ...]]] = {}
    base, base_in = build("resnet50")
    timed["resnet50 (NCHW)"] = (base, base_in)
    base_cl = torchvision.models.resnet50().eval().to(memory_format=torch.channels_last)
    base_cl.load_state_dict(base.state_dict())
    timed["resnet50 (channels-last)"] = (base_cl, tuple(t.contiguous(memory_format=torch.channels_last)
                                                        for t in base_in))
    eager, eager_in = build("ssma-r50")
    timed["ssma-r50 eager"] = (eager, eager_in)
    for name in names:
        model, inputs = build(name)
        if name == "ssma-r50":
            model.load_state_dict(eager.state_dict())
            with torch.inference_mode():
                reference = eager(*inputs)["out"]
        model = model.optimize_for_inference()
        if name == "ssma-r50":
            with torch.inference_mode():
                diff = (model(*inputs)["out"] - reference).abs().max().item()
            print(f"ssma-r50 optimised vs eager: max |diff| / max |logit| = {diff / reference.abs().max():.1e}")
        timed[name] = (model, inputs)

    times: dict[str, list[float]] = {k: [] for k in timed}
    with torch.inference_mode():
        for model, inputs in timed.values():  # warm-up (oneDNN primitive creation)
            model(*inputs)
        for run in range(args.runs):
            for key, (model, inputs) in timed.items():
                t = time.perf_counter()
                model(*inputs)
                times[key].append(time.perf_counter() - t)
            print(f"run {run + 1}/{args.runs}: " + ", ".join(f"{k} {v[-1]:.2f}s" for k, v in times.items()),
                  flush=True)

    med = {k: statistics.median(v) for k, v in times.items()}
    b_nchw, b_cl = med["resnet50 (NCHW)"], med["resnet50 (channels-last)"]
    print(f"\n{args.threads} threads, fp32, batch 1, median of {args.runs}; models at {SIZE[0]}x{SIZE[1]}, "
          f"resnet50 at {BASELINE_SIZE[0]}x{BASELINE_SIZE[1]}")
    print("| model | params | GFLOPs | peak RSS MiB (forward) | median s | min s | / r50 NCHW | / r50 CL |")
    print("|---|---|---|---|---|---|---|---|")
    for key, v in times.items():
        name = key.split(" ")[0]
        model = timed[key][0]
        gflops = flops(name) / 1e9
        mem = "" if "eager" in key or "channels-last" in key else "{:.0f} ({:+.0f})".format(*peak_memory(name))
        print(f"| {key} | {ssma.count_parameters(model) / 1e6:.2f} M | {gflops:.1f} | {mem} | {med[key]:.2f} | "
              f"{min(v):.2f} | {med[key] / b_nchw:.2f} | {med[key] / b_cl:.2f} |")
    ratio = med["ssma-r50"] / b_nchw
    print(f"\nSSMA (optimised) / ResNet-50 (NCHW): {ratio:.2f} (target <= {TARGET}); "
          f"/ ResNet-50 (channels-last): {med['ssma-r50'] / b_cl:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
