"""Forward time and peak memory of SCADC's input networks, PSMNet and SSDC, against ResNet-50 in the same run.

    python bench/bench_input_networks.py [--runs 3] [--threads 2] [--sizes 1216x352,414x125] [--device auto] [--onnx]
                                         [--allow-loaded]

At each size (WIDTHxHEIGHT; default the KITTI Depth Completion crop 1216x352 and the demo world's 414x125) five forwards
are timed, batch 1, fp32, interleaved call by call so that load from other processes hits them alike: PSMNet
(stacked hourglass, maxdisp 192: the released KITTI configuration) and SSDC (rgbd, ResNet-34), each as built
(eval mode) and in the inference form (``optimize_for_inference``: BatchNorm folded), and
``torchvision.models.resnet50`` (3 channels, the same size). Weights are random (the time does not depend on
them). It prints each median of ``--runs`` (after one warm-up forward) and its ratio to ResNet-50.

With ``--onnx`` (CPU only; needs onnx, onnxscript and onnxruntime) PSMNet and SSDC are also exported as
``depthseg export psmnet|ssdc`` exports them (the random weights written as a released checkpoint, the graph traced
at the first size, dynamic) and timed in onnxruntime (``intra_op_num_threads`` = ``--threads``) beside the PyTorch
forwards, as ``psmnet-onnx`` and ``ssdc-onnx`` (no peak memory for them).

Peak memory of one forward: on CUDA ``torch.cuda.max_memory_allocated`` minus the allocation before it; on the CPU
each model runs in a fresh process and the figure is the peak resident set of its second forward minus the resident
set just before it (Linux's ``VmHWM``, reset through ``/proc/self/clear_refs`` just before, so that building the
model and the first call's loading of library code do not count; ``getrusage``'s ``ru_maxrss`` would also hold the
parent process's peak). PSMNet pads a side below 256 rows or columns to 256 (its SPP needs it), so at the demo size
it computes a 416x256 frame.

The header is every bench's machine line (``bench/_machine.py``: the CPU model, torch's CPU capability, the load
average) with the device; on the CPU, when the 1-minute load is above the core count, it refuses to report (other
work is sharing the cores) unless ``--allow-loaded``, which marks every line.
"""

from __future__ import annotations

import argparse
import json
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
from scadc.inputs import psmnet, ssdc  # noqa: E402

MODELS = ("psmnet", "psmnet-fast", "ssdc", "ssdc-fast", "resnet50")
ONNX_MODELS = ("psmnet-onnx", "ssdc-onnx")


def _build(name: str, H: int, W: int, device: str):
    """(module, its input tuple) for one model, on ``device``."""
    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    if name == "resnet50":
        import torchvision

        net = torchvision.models.resnet50(weights=None).eval()
        x: tuple[torch.Tensor, ...] = (torch.rand(1, 3, H, W, generator=g),)
    elif name.startswith("psmnet"):
        net = psmnet.build_psmnet("stackhourglass", 192).eval()
        if name.endswith("fast"):
            net = psmnet.optimize_for_inference(net)
        left = psmnet.normalize(255 * torch.rand(1, 3, H, W, generator=g))
        x = (left, left.roll(8, -1))
    else:
        net = ssdc.DepthCompletionNet("rgbd", 34).eval()
        if name.endswith("fast"):
            net = ssdc.optimize_for_inference(net)
        sparse = torch.where(torch.rand(1, 1, H, W, generator=g) < 0.05, 80 * torch.rand(1, 1, H, W, generator=g),
                             torch.zeros(()))
        x = (255 * torch.rand(1, 3, H, W, generator=g), sparse)
    return net.to(device), tuple(t.to(device) for t in x)


def onnx_sessions(H: int, W: int, threads: int, folder: Path) -> dict[str, object]:
    """``{"psmnet-onnx", "ssdc-onnx"}`` -> onnxruntime session of the random networks of :func:`_build`, written to
    ``folder`` as released checkpoints and exported by ``depthseg export``'s specs, traced at ``H x W``."""
    import onnxruntime as ort

    from depthseg.cli.export import EXPORTS
    from depthseg.export import export_onnx

    torch.manual_seed(0)
    files = {"psmnet": ({"state_dict": {"module." + k: v for k, v in
                                        psmnet.build_psmnet("stackhourglass", 192).state_dict().items()}}, "tar"),
             "ssdc": ({"model": ssdc.DepthCompletionNet("rgbd", 34).state_dict()}, "pth.tar")}
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    sessions = {}
    for name, (obj, ext) in files.items():
        checkpoint, out = folder / f"{name}.{ext}", folder / f"{name}.onnx"
        torch.save(obj, checkpoint)
        export_onnx(EXPORTS[name], checkpoint, out, size=(H, W), check=False)
        sessions[f"{name}-onnx"] = ort.InferenceSession(str(out), options, providers=["CPUExecutionProvider"])
    return sessions


def _onnx_forward(session, name: str, H: int, W: int):
    """(callable, its numpy inputs): one onnxruntime forward on the inputs :func:`_build` gives the PyTorch model."""
    _, x = _build(name.replace("-onnx", "-fast"), H, W, "cpu")
    names = [i.name for i in session.get_inputs()]
    feed = {n: t.numpy() for n, t in zip(names, x)}
    return (lambda *_: session.run(None, feed)), ()


def _sync(device: str) -> None:
    if device == "cuda":
        torch.cuda.synchronize()


def _rss_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def _reset_peak_rss() -> bool:
    """Start the process's peak resident set afresh (Linux: ``5`` to ``/proc/self/clear_refs``), so that the peak
    after the forward is the forward's and not that of building the model."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def _peak_rss_mib() -> float:
    """The peak resident set since :func:`_reset_peak_rss`: ``VmHWM`` of ``/proc/self/status``. (``getrusage``'s
    ``ru_maxrss`` is no use here: Linux keeps in it the parent's peak at ``fork``, across ``exec``, and the reset
    does not clear that.)"""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def peak_memory(name: str, H: int, W: int, device: str) -> float:
    """MiB of one forward above what was allocated (CUDA) or resident (CPU, a fresh process) before it."""
    net, x = _build(name, H, W, device)
    with torch.inference_mode():
        if device == "cuda":
            torch.cuda.synchronize()
            torch.cuda.reset_peak_memory_stats()
            before = torch.cuda.memory_allocated()
            net(*x)
            torch.cuda.synchronize()
            return (torch.cuda.max_memory_allocated() - before) / 2**20
        net(*x)  # warm-up: the first forward also maps library code and kernels into the resident set
        before = _rss_mib()
        if not _reset_peak_rss():
            return float("nan")  # the lifetime peak would include building the model
        net(*x)
    return _peak_rss_mib() - before


def _memory_in_subprocess(name: str, H: int, W: int, threads: int) -> float:
    res = subprocess.run([sys.executable, __file__, "--memory-of", name, "--sizes", f"{W}x{H}", "--threads",
                          str(threads), "--device", "cpu"], capture_output=True, text=True, check=True)
    return json.loads(res.stdout)["peak_mib"]


def parse_sizes(text: str) -> list[tuple[int, int]]:
    """``"1216x352,414x125"`` (WIDTHxHEIGHT each) -> ``[(H, W), ...]``."""
    return [parse_size(item, "--sizes").hw for item in text.split(",")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="timed forwards per model and size (median)")
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    ap.add_argument("--sizes", default="1216x352,414x125", help=f"input sizes, comma-separated, each {SIZE_HELP}")
    ap.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    ap.add_argument("--onnx", action="store_true", help="also time the ONNX exports in onnxruntime (CPU)")
    ap.add_argument("--memory-of", choices=MODELS, help=argparse.SUPPRESS)  # internal: the child process
    _machine.add_arguments(ap)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    device = ("cuda" if torch.cuda.is_available() else "cpu") if args.device == "auto" else args.device
    sizes = parse_sizes(args.sizes)
    if args.memory_of:
        print(json.dumps({"peak_mib": peak_memory(args.memory_of, *sizes[0], device)}))
        return

    _machine.start(args, "bench_input_networks", timed=device == "cpu",
                   note=f"device {device}" + (f" ({torch.cuda.get_device_name()})" if device == "cuda" else ""))
    if device == "cuda":
        torch.backends.cudnn.allow_tf32 = False  # full float32, as the official code and the depth sources run
    if args.onnx and device != "cpu":
        ap.error("--onnx times onnxruntime on the CPU: use --device cpu")
    sessions = {}
    if args.onnx:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            sessions = onnx_sessions(*sizes[0], args.threads, Path(tmp))  # dynamic: one export for every size
    timed = MODELS + tuple(sessions)
    for H, W in sizes:
        nets = {name: _build(name, H, W, device) for name in MODELS}
        nets.update({name: _onnx_forward(session, name, H, W) for name, session in sessions.items()})
        times: dict[str, list[float]] = {name: [] for name in timed}
        with torch.inference_mode():
            for net, x in nets.values():  # warm-up
                net(*x)
            _sync(device)
            for _ in range(args.runs):
                for name, (net, x) in nets.items():
                    _sync(device)
                    t0 = time.perf_counter()
                    net(*x)
                    _sync(device)
                    times[name].append(time.perf_counter() - t0)
        del nets
        med = {name: statistics.median(v) for name, v in times.items()}
        print(f"forward {W}x{H}, batch 1, fp32, median of {args.runs}:")
        for name in timed:
            print(f"  {name:12s} {1000 * med[name]:9.1f} ms   {med[name] / med['resnet50']:6.2f}x ResNet-50")
        how = ("torch.cuda.max_memory_allocated" if device == "cuda"
               else "a fresh process's second forward, peak RSS minus RSS before")
        print(f"peak memory of one forward at {W}x{H} ({how}):")
        for name in MODELS:
            if device == "cuda":
                mib = peak_memory(name, H, W, device)
            else:
                mib = _memory_in_subprocess(name, H, W, args.threads)
            print(f"  {name:12s} {mib:9.0f} MiB")


if __name__ == "__main__":
    main()
