"""Frames a second of the chain a user runs on new data, stage by stage, in PyTorch and in ONNX Runtime, on the CPU.

    python bench/bench_inference.py [--size 1242x375] [--frames 4] [--runs 3] [--threads 2] [--backbone resnet50]
                                    [--width 1] [--no-onnx] [--allow-loaded]

The chain is the one of ``depthseg depth --source sgbm``, ``--source ipbasic``, ``--source scadc:checkpoint=...``
and ``depthseg predict --depth``, frame by frame on a synthetic world at ``--size`` (WIDTHxHEIGHT, KITTI's 1242x375
by default):

  read      the left and right images, the sparse lidar and the calibration (``load_frame``)
  sgbm      OpenCV SGBM and disparity -> depth (the ``sgbm`` source)
  ipbasic   IP-Basic ``fill_in_fast`` of the lidar (the ``ipbasic`` source)
  scadc     SCADC (``configs/scadc_kitti.yaml``'s network, random weights, its fast form) over the two maps and the
            lidar, with the source's conversions (the ``scadc`` source)
  encoding  hole filling and HHA of SCADC's depth, normalised (what ``predict`` feeds the depth branch)
  ssma      SSMA (``configs/ssma_kitti.yaml``, ResNet-50, random weights, loaded by ``load_predictor`` as
            ``predict`` loads it) as ``predict`` runs it: padding, the forward, the argmax
  write     the prediction as a PNG

For each stage it prints the milliseconds inside the chain (median over the frames of the timed passes) beside the
stage's own bench: the same core call alone in a hot loop on the same inputs (``compute_disparity``, ``fill_in_fast``,
the SCADC network on tensors, ``encode``, the SSMA network on padded tensors), as ``bench_depth_sources``,
``bench_ipbasic``, ``bench_scadc``, ``bench_encodings`` and ``bench_ssma`` time them. The chain's wall time against
the sum of those own benches is what the chain loses to I/O, conversions and Python. The ONNX Runtime column runs
the same chain with SCADC and SSMA exported by ``depthseg.export.export_onnx`` with ``depthseg export``'s specs
(``depthseg.cli.export.EXPORTS``; CPU execution provider, ``--threads``
intra-op threads); it also prints how far ONNX Runtime's outputs are from PyTorch's. ``optimize_for_inference``'s
SSMA (which ``predict`` does not use) is timed beside, for reference. The first pass over the frames is a warm-up.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.nn import functional as nnf

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import _machine  # noqa: E402

from depthseg.cli import main as depthseg_main  # noqa: E402
from depthseg.completion.task import ScadcTrainConfig  # noqa: E402
from depthseg.data.layout import DatasetLayout  # noqa: E402
from depthseg.depth.frame import load_frame  # noqa: E402
from depthseg.depth.generate import dataset_frames  # noqa: E402
from depthseg.depth.ipbasic import fill_in_fast  # noqa: E402
from depthseg.depth.registry import build_source  # noqa: E402
from depthseg.depth.stereo import SGBMParams, compute_disparity  # noqa: E402
from depthseg.encodings import encode, normalise_rgb, prepare  # noqa: E402
from depthseg.engine.config import config_to_dict, load_config  # noqa: E402
from depthseg.errors import DepthsegError  # noqa: E402
from depthseg.geometry.image_size import SIZE_HELP, ImageSize, parse_size  # noqa: E402
from depthseg.io.atomic import atomic_write_png  # noqa: E402
from depthseg.segmentation.architectures import architecture  # noqa: E402
from depthseg.segmentation.config import SegConfig  # noqa: E402
from depthseg.segmentation.inference import STRIDE, load_predictor  # noqa: E402
from scadc import build_scadc  # noqa: E402

CONFIGS = REPO / "configs"
STAGES = ("read", "sgbm", "ipbasic", "scadc", "encoding", "ssma", "write")


def median_ms(fn, runs: int) -> float:
    fn()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000 * statistics.median(times)


def make_world(root: Path, size: ImageSize, frames: int) -> DatasetLayout:
    """A one-drive synthetic world of ``frames`` semantics frames, matched into a dataset."""
    world = root / "world"
    # a drive of n raw frames publishes n - 1 (each semantics frame's "_11" image is the next raw frame)
    for argv in (["synth", "--out", str(world), "--drives", "1", "--frames-per-drive", str(frames + 1), "--size",
                  str(size), "--semantics-every", "1", "--seed", "0"],
                 ["match-raw", "--semantics", f"{world}/data_semantics", "--raw", f"{world}/raw", "--mapping",
                  f"{world}/devkit/mapping/train_mapping.txt", "--out", str(root / "rgbd")]):
        with contextlib.redirect_stdout(io.StringIO()) as said:
            status = depthseg_main(argv)
        if status != 0:
            raise SystemExit(f"bench_inference: depthseg {argv[0]} failed: {said.getvalue()[-500:]}")
    return DatasetLayout(root / "rgbd")


def make_checkpoints(root: Path, args: argparse.Namespace) -> tuple[Path, Path]:
    """A train-depth checkpoint of SCADC and a train-seg checkpoint of SSMA (random weights, the KITTI configs)."""
    torch.manual_seed(0)
    scadc_cfg = load_config(ScadcTrainConfig, CONFIGS / "scadc_kitti.yaml", ["data.stereo=sgbm", "data.lidar=ipbasic"])
    net = build_scadc(scadc_cfg.model)
    scadc_ckpt = root / "scadc.pt"
    torch.save({"model": net.state_dict(), "config": config_to_dict(scadc_cfg), "step": 0, "version": 1}, scadc_ckpt)
    overrides = ["model.weights_backbone=none", "fusion.rgb_checkpoint=", "fusion.depth_checkpoint=",
                 "data.depth_source=scadc"]
    overrides += [f"model.backbone={args.backbone}"] if args.backbone else []
    overrides += [f"model.width={args.width}"] if args.width else []
    seg_cfg = load_config(SegConfig, CONFIGS / "ssma_kitti.yaml", overrides)
    ssma_ckpt = root / "ssma.pt"
    model = architecture(seg_cfg).build(seg_cfg, backbone_weights=False)
    torch.save({"model": model.state_dict(), "config": config_to_dict(seg_cfg), "step": 0, "version": 1}, ssma_ckpt)
    return scadc_ckpt, ssma_ckpt


class OnnxModels:
    """SCADC and SSMA exported with ``depthseg.export.export_onnx`` (the specs ``depthseg export`` uses) and run by
    ONNX Runtime."""

    def __init__(self, root: Path, scadc_ckpt: Path, ssma_ckpt: Path, threads: int) -> None:
        import onnxruntime as ort

        from depthseg.cli.export import EXPORTS
        from depthseg.export import export_onnx

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        paths = {}
        for name, ckpt in (("scadc", scadc_ckpt), ("ssma", ssma_ckpt)):
            t0 = time.perf_counter()
            paths[name] = export_onnx(EXPORTS[name], ckpt, root / f"{name}.onnx", size=(64, 128), check=False).path
            print(f"exported {name} to ONNX in {time.perf_counter() - t0:.0f} s", flush=True)
        self.scadc = ort.InferenceSession(str(paths["scadc"]), opts, providers=["CPUExecutionProvider"])
        self.ssma = ort.InferenceSession(str(paths["ssma"]), opts, providers=["CPUExecutionProvider"])

    def depth(self, stereo: np.ndarray, lidar: np.ndarray, sparse: np.ndarray) -> np.ndarray:
        feed = {n: np.ascontiguousarray(a, np.float32)[None, None] for n, a in
                zip(("stereo", "lidar", "sparse"), (stereo, lidar, sparse))}
        return self.scadc.run(["depth"], feed)[0][0, 0]

    def logits(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """``[K, H, W]`` logits of normalised ``[3, H, W]`` inputs, padded as FramePredictor pads them."""
        h, w = rgb.shape[-2:]
        pad = ((0, 0), (0, 0), (0, -h % STRIDE), (0, -w % STRIDE))
        feed = {"rgb": np.pad(rgb[None], pad, mode="edge"), "depth": np.pad(depth[None], pad, mode="edge")}
        return self.ssma.run(["out"], feed)[0][0, :, :h, :w]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", default="1242x375", help=f"the frames' size, {SIZE_HELP} (default)")
    p.add_argument("--frames", type=int, default=4, help="frames timed a pass (default 4)")
    p.add_argument("--runs", type=int, default=3, help="timed passes over the frames, after one warm-up pass")
    p.add_argument("--threads", type=int, default=2, help="torch, OpenCV and ONNX Runtime threads (default 2)")
    p.add_argument("--backbone", default="", help="replace SSMA's ResNet-50 (e.g. resnet18 for a quick run)")
    p.add_argument("--width", type=float, default=0.0, help="replace SSMA's width")
    p.add_argument("--no-onnx", action="store_true", help="skip the ONNX Runtime column")
    _machine.add_arguments(p)
    args = p.parse_args()
    try:
        size = parse_size(args.size, minimum=16)
    except DepthsegError as e:
        p.error(str(e))
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    _machine.start(args, "bench_inference", note=f"{cv2.getNumThreads()} OpenCV threads")
    tmp = Path(tempfile.mkdtemp(prefix="bench_inference_"))
    try:
        return run(args, size, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def run(args: argparse.Namespace, size: ImageSize, tmp: Path) -> int:
    t0 = time.perf_counter()
    layout = make_world(tmp, size, args.frames)
    ids = dataset_frames(layout, "all")
    scadc_ckpt, ssma_ckpt = make_checkpoints(tmp, args)
    sgbm, ipbasic = build_source("sgbm"), build_source("ipbasic")
    scadc = build_source("scadc", [f"checkpoint={scadc_ckpt}"])  # --source-arg: any path, taken verbatim
    segmenter = load_predictor(ssma_ckpt)
    enc = segmenter.encoding
    onnx = None if args.no_onnx else OnnxModels(tmp, scadc_ckpt, ssma_ckpt, args.threads)
    print(f"set-up (world of {len(ids)} frames at {size}, checkpoints, export) "
          f"{time.perf_counter() - t0:.0f} s", flush=True)

    def chain(fid: str, out: Path, engine: str) -> tuple[dict[str, float], float, dict]:
        ms: dict[str, float] = {}
        keep: dict = {}
        start = last = time.perf_counter()

        def lap(stage: str) -> None:
            nonlocal last
            now = time.perf_counter()
            ms[stage] = 1000 * (now - last)
            last = now

        frame = load_frame(layout, fid)
        lap("read")
        stereo = sgbm.compute(frame)
        lap("sgbm")
        lidar = ipbasic.compute(frame)
        lap("ipbasic")
        if engine == "torch":
            depth = scadc.compute(dataclasses.replace(frame, inputs={"sgbm": stereo, "ipbasic": lidar}))
        else:
            depth = onnx.depth(stereo, lidar, frame.sparse_depth)
        lap("scadc")
        x = encode(prepare(depth, enc), frame.K, enc)
        lap("encoding")
        if engine == "torch":
            pred = segmenter.predict(frame.rgb_left, x)
        else:
            logits = onnx.logits(normalise_rgb(frame.rgb_left), x)
            pred = logits.argmax(0).astype(np.uint8)
        lap("ssma")
        atomic_write_png(out / f"{fid}.png", pred)
        lap("write")
        keep.update(frame=frame, stereo=stereo, lidar=lidar, depth=depth, x=x, pred=pred)
        return ms, 1000 * (time.perf_counter() - start), keep

    results = {}
    for engine in ("torch", *(() if onnx is None else ("onnx",))):
        per_stage: dict[str, list[float]] = {s: [] for s in STAGES}
        totals, kept = [], {}
        for r in range(args.runs + 1):
            for fid in ids:
                ms, total, keep = chain(fid, tmp / f"pred_{engine}", engine)
                if r > 0:
                    for s in STAGES:
                        per_stage[s].append(ms[s])
                    totals.append(total)
                kept[fid] = keep
        results[engine] = ({s: statistics.median(v) for s, v in per_stage.items()}, statistics.median(totals), kept)
        print(f"{engine} chain: {len(totals)} frames timed", flush=True)

    # each stage's own bench: the core call alone, hot, on the first frame's inputs
    k = results["torch"][2][ids[0]]
    frame, n = k["frame"], max(3, args.runs)
    net = scadc._network()
    t = [torch.from_numpy(np.ascontiguousarray(a, np.float32))[None, None]
         for a in (k["stereo"], k["lidar"], frame.sparse_depth)]
    rgb_t = torch.from_numpy(normalise_rgb(frame.rgb_left))[None]
    d_t = torch.from_numpy(k["x"])[None]
    H, W = rgb_t.shape[-2:]
    pad = (0, -W % STRIDE, 0, -H % STRIDE)
    rgb_p, d_p = nnf.pad(rgb_t, pad, mode="replicate"), nnf.pad(d_t, pad, mode="replicate")
    model = segmenter.model
    fast = model.optimize_for_inference()  # a new module; model is left as it is

    def forward(m):
        with torch.inference_mode():
            return m(rgb_p, d_p)

    def scadc_forward():
        with torch.inference_mode():
            return net(*t)

    own = {
        "sgbm": median_ms(lambda: compute_disparity(frame.rgb_left, frame.rgb_right, SGBMParams()), n),
        "ipbasic": median_ms(lambda: fill_in_fast(frame.sparse_depth.copy(), extrapolate=True, blur_type="gaussian"),
                             n),
        "scadc": median_ms(scadc_forward, n),
        "encoding": median_ms(lambda: encode(prepare(k["depth"], enc), frame.K, enc), n),
        "ssma": median_ms(lambda: forward(model), n),
    }
    fast_ms = median_ms(lambda: forward(fast), n)
    own_onnx = dict(own)
    if onnx is not None:
        x_rgb = normalise_rgb(frame.rgb_left)
        own_onnx["scadc"] = median_ms(lambda: onnx.depth(k["stereo"], k["lidar"], frame.sparse_depth), n)
        own_onnx["ssma"] = median_ms(lambda: onnx.logits(x_rgb, k["x"]), n)

    print(f"\nthe chain on new data, {size}, {args.threads} threads, median over {len(ids)} frames x "
          f"{args.runs} passes (ms)")
    engines = list(results)
    head = "| stage | " + " | ".join(f"{e} chain | {e} own bench" for e in engines) + " |"
    print(head)
    print("|---" * (1 + 2 * len(engines)) + "|")
    for s in STAGES:
        cells = []
        for e in engines:
            mine = own if e == "torch" else own_onnx
            cells += [f"{results[e][0][s]:.1f}", f"{mine[s]:.1f}" if s in mine else "-"]
        print(f"| {s} | " + " | ".join(cells) + " |")
    sums = []
    for e in engines:
        mine = own if e == "torch" else own_onnx
        sums += [f"{sum(results[e][0].values()):.1f}", f"{sum(mine.values()):.1f}"]
    print("| sum of stages | " + " | ".join(sums) + " |")
    print("| chain (wall) | " + " | ".join(f"{results[e][1]:.1f} | -" for e in engines) + " |")
    for e in engines:
        mine = own if e == "torch" else own_onnx
        chain_ms, own_sum = results[e][1], sum(mine.values())
        print(f"{e}: {1000 / chain_ms:.2f} frames/s; the chain takes {chain_ms:.0f} ms a frame against {own_sum:.0f} "
              f"ms of its stages' own benches: {chain_ms - own_sum:+.0f} ms ({100 * (chain_ms / own_sum - 1):+.0f} %) "
              f"to I/O, conversions and Python")
    print(f"ssma in optimize_for_inference form (not what predict runs): {fast_ms:.1f} ms own bench, against "
          f"{own['ssma']:.1f} ms as built")
    if onnx is not None:
        d_err = max(float(np.abs(results["onnx"][2][f]["depth"] - results["torch"][2][f]["depth"]).max()) for f in ids)
        agree = np.mean([(results["onnx"][2][f]["pred"] == results["torch"][2][f]["pred"]).mean() for f in ids])
        print(f"ONNX Runtime vs PyTorch: SCADC depth max |diff| {d_err:.2e} m; SSMA predictions agree on "
              f"{100 * agree:.3f} % of pixels")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
