"""The GPU path in one command (``make gpu-check``): train, infer, launch and resume on the synthetic world, timed.

    python bench/gpu_check.py [--size kitti|WxH] [--steps 8] [--runs 10] [--backbone B] [--width W] [--batch N]
                              [--infer-batches 1,8] [--models scadc,adapnet,ssma] [--rows train,infer,launch]
                              [--no-compile | --compile] [--keep DIR] [--allow-loaded]

It builds a small synthetic world at ``--size`` (``depthseg synth``, ``match-raw``, ``depth`` sgbm and ipbasic;
``kitti``: 1242x375 frames and the KITTI configs' crops and batch sizes) and, for SCADC
(``configs/scadc_kitti.yaml``), AdapNet++ (``adapnet_rgb_kitti.yaml``) and SSMA (``ssma_kitti.yaml``; ResNet-50,
ImageNet weights not fetched, no experts), prints one table:

* training on one fixed batch of the world (the task's own loss and optimiser): fp32, bf16 autocast, fp16
  autocast with ``torch.amp.GradScaler``, fp32 channels-last, and ``torch.compile`` (its first step includes the
  compilation; a failure gives its one-line reason): loss finite and decreasing (first -> last), the median step
  (CUDA-synchronised), images/s and peak memory (``torch.cuda.max_memory_allocated``);
* inference at each ``--infer-batches`` size on validation frames: fp32, fp16 autocast, channels-last and the
  model's ``optimize_for_inference`` form: median latency of ``--runs`` synchronised calls after warm-up,
  images/s, peak memory;
* ``torchrun --nproc_per_node 1 -m depthseg train-seg`` (SSMA) for one step, ``--stop-after 1`` then
  ``--resume auto`` to the second; and one SSMA step under DistributedDataParallel in a torchrun process group of
  one (NCCL on CUDA, Gloo on CPU: with one process ``train-seg`` itself starts no process group);
* ``train.deterministic=true``: two ``train-seg`` runs of SSMA, their logged losses bit for bit and their
  weights (cuBLAS' ``CUBLAS_WORKSPACE_CONFIG`` is set by the engine).

Without CUDA it says so in one line and runs the same rows on the CPU with small defaults (208x64 frames, ResNet-18
at width 0.25, batch 2; ``torch.compile`` only with ``--compile``: it compiles for minutes there; fp16 autocast runs,
slowly, on the CPU's kernels) and exits 0 unless a row fails; its CPU timings check the code path, they are not
figures. A row that breaks prints its one-line reason and the script exits 1 at the end. With CUDA the machine
line and the refusal on a loaded machine are those of every bench (``bench/_machine.py``).
"""

from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import _machine  # noqa: E402

from depthseg.cli import main as depthseg_main  # noqa: E402
from depthseg.completion.task import ScadcTask, ScadcTrainConfig  # noqa: E402
from depthseg.engine.config import load_config  # noqa: E402
from depthseg.engine.optim import build_optimizer  # noqa: E402
from depthseg.errors import DepthsegError  # noqa: E402
from depthseg.geometry.image_size import SIZE_HELP, ImageSize  # noqa: E402
from depthseg.geometry.image_size import parse_size as parse_image_size  # noqa: E402
from depthseg.segmentation.architectures import architecture  # noqa: E402
from depthseg.segmentation.config import SegConfig  # noqa: E402
from depthseg.segmentation.tasks import SegmentationTask  # noqa: E402

CONFIGS = REPO / "configs"
KITTI_SIZE = (375, 1242)
MODELS = ("scadc", "adapnet", "ssma")
ROWS = ("train", "infer", "launch")
GPU_DEFAULTS = {"size": "kitti", "runs": 10, "backbone": "", "width": 0.0, "batch": 0, "infer_batches": "1,8"}
#: without CUDA the rows check the code path: a small world and a small backbone, so that it takes minutes
CPU_DEFAULTS = {"size": "208x64", "runs": 2, "backbone": "resnet18", "width": 0.25, "batch": 2, "infer_batches": "1,2"}
CL = torch.channels_last
PRECISIONS = {"fp32": None, "bf16": torch.bfloat16, "fp16": torch.float16}


@dataclasses.dataclass
class Row:
    model: str
    row: str
    batch: int | str = ""
    ms: float | None = None
    per_s: float | None = None
    peak_mib: float | None = None
    loss: str = ""
    check: str = "ok"

    @property
    def failed(self) -> bool:
        return not (self.check == "ok" or self.check.startswith(("ok", "skipped", "not tried")))


# ---- the device ------------------------------------------------------------------------------------------------


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def reset_peak(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(device)


def peak_mib(device: torch.device) -> float | None:
    return torch.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else None


def one_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0][:160] if text else ''}"


def to_device(batch: dict, device: torch.device, channels_last: bool = False) -> dict:
    out = {}
    for k, v in batch.items():
        if isinstance(v, torch.Tensor):
            v = v.to(device, non_blocking=True)
            if channels_last and v.dim() == 4:
                v = v.contiguous(memory_format=CL)
        out[k] = v
    return out


# ---- the world and the models -----------------------------------------------------------------------------------


def build_world(root: Path, size: tuple[int, int], workers: int) -> Path:
    """A two-drive synthetic world at ``size`` (H, W) in the dataset layout with sgbm and ipbasic depth."""
    h, w = size
    world, data = root / "world", root / "rgbd"
    steps = [
        ["synth", "--out", str(world), "--drives", "2", "--frames-per-drive", "4", "--size", f"{w}x{h}",
         "--semantics-every", "1", "--seed", "0", "--lidar-gt", "every", "--workers", str(workers)],
        ["match-raw", "--semantics", f"{world}/data_semantics", "--raw", f"{world}/raw", "--mapping",
         f"{world}/devkit/mapping/train_mapping.txt", "--out", str(data), "--dense-depth", f"{world}/dense_depth",
         "--depth-annotated", f"{world}/data_depth_annotated"],
        ["depth", "--data", str(data), "--source", "sgbm", "--workers", str(workers)],
        ["depth", "--data", str(data), "--source", "ipbasic", "--workers", str(workers)],
    ]
    for argv in steps:
        if depthseg_main(argv) != 0:
            raise RuntimeError(f"depthseg {' '.join(argv[:1])} failed")
    return data


@dataclasses.dataclass
class Subject:
    """One model of the check: its task, config, how to call it, one training batch and inference samples."""

    name: str
    task: object
    cfg: object
    call: Callable[[torch.nn.Module, dict], torch.Tensor]  # (model, batch) -> the main output tensor
    train_batch: dict
    infer_samples: list[dict]


def seg_overrides(data: Path, size: tuple[int, int], args: argparse.Namespace, kitti: bool) -> list[str]:
    o = [f"data.root={data}", "model.weights_backbone=none", "fusion.rgb_checkpoint=", "fusion.depth_checkpoint=",
         "train.workers=0"]
    if args.backbone:
        o.append(f"model.backbone={args.backbone}")
    if args.width:
        o.append(f"model.width={args.width}")
    if not kitti:
        o += [f"augment.crop=[{min(384, size[0])},{min(768, size[1])}]", "augment.val_size=[0,0]"]
    if args.batch:
        o.append(f"train.batch_size={args.batch}")
    return o


def subjects(data: Path, size: tuple[int, int], args: argparse.Namespace) -> list[Subject]:
    kitti = size == KITTI_SIZE
    out = []
    np.random.seed(0)
    for name in args.models:
        if name == "scadc":
            crop = (min(352, size[0] // 4 * 4), min(1216, size[1] // 4 * 4))
            o = [f"data.root={data}", "data.stereo=sgbm", "data.lidar=ipbasic", f"data.crop=[{crop[0]},{crop[1]}]",
                 "train.workers=0"] + ([f"train.batch_size={args.batch}"] if args.batch else [])
            cfg = load_config(ScadcTrainConfig, CONFIGS / "scadc_kitti.yaml", o)
            task = ScadcTask(cfg)
            train, val = task.train_dataset(), task.val_dataset()

            def call(model, b):
                return model(b["stereo"], b["lidar"], b["sparse"]).depth
        else:
            cfg = load_config(SegConfig, CONFIGS / f"{'adapnet_rgb' if name == 'adapnet' else 'ssma'}_kitti.yaml",
                              seg_overrides(data, size, args, kitti))
            task = SegmentationTask(cfg)
            train, val = task.train_dataset(), task.val_dataset()

            def call(model, b, cfg=cfg):
                return architecture(cfg).forward(model, cfg, b)["out"]
        bs = cfg.train.batch_size
        batch = torch.utils.data.default_collate([train[i % len(train)] for i in range(bs)])
        samples = [val[i % len(val)] for i in range(max(args.infer_batches))]
        out.append(Subject(name, task, cfg, call, batch, samples))
    return out


# ---- the rows -----------------------------------------------------------------------------------------------------


def train_row(s: Subject, device: torch.device, label: str, precision: str, channels_last: bool, compiled: bool,
              steps: int) -> Row:
    """``steps`` training steps on the fixed batch (the first two untimed: warm-up, or compilation)."""
    torch.manual_seed(0)
    row = Row(s.name, f"train {label}", s.cfg.train.batch_size)
    reset_peak(device)
    model = s.task.build_model().to(device).train()
    if channels_last:
        model = model.to(memory_format=CL)
    groups = s.task.param_groups(model) if hasattr(s.task, "param_groups") else model.parameters()
    opt = build_optimizer(groups, s.cfg.train)
    net = model
    if compiled:
        try:
            net = torch.compile(model)
        except Exception as e:  # noqa: BLE001 (any failure is the row's reason)
            row.check = f"torch.compile: {one_line(e)}"
            return row
    batch = to_device(s.train_batch, device, channels_last)
    dtype = PRECISIONS[precision]
    scaler = torch.amp.GradScaler(device.type, enabled=precision == "fp16")
    losses, times, skipped = [], [], 0
    # fp16: the scaler skips the steps whose scaled gradients overflow while it lowers its scale (from 65536, as
    # the engine's); on CUDA go on until `steps` steps were applied (at most 16 more)
    cap = steps + (16 if precision == "fp16" and device.type == "cuda" else 0)
    i = -1
    while i + 1 < cap and (i + 1 < steps or i + 1 - skipped < steps):
        i += 1
        sync(device)
        t0 = time.perf_counter()
        try:
            with torch.autocast(device.type, dtype=dtype or torch.float32, enabled=dtype is not None):
                loss = s.task.training_step(net, batch)["total"]
            opt.zero_grad(set_to_none=True)
            scaler.scale(loss).backward()
            scale = scaler.get_scale() if scaler.is_enabled() else None
            scaler.step(opt)
            scaler.update()
            sync(device)
        except Exception as e:  # noqa: BLE001
            row.check = f"step {i + 1}: {'torch.compile: ' if compiled and i == 0 else ''}{one_line(e)}"
            return row
        elapsed = time.perf_counter() - t0
        if scale is not None and scaler.get_scale() < scale:
            skipped += 1  # the scaler found inf/NaN gradients and skipped this step
        if compiled and i == 0:
            row.row += f" (first step {elapsed:.1f} s)"
        if i >= 2:
            times.append(elapsed)
        losses.append(float(loss.detach().float()))
    row.ms = 1000 * statistics.median(times)
    row.per_s = s.cfg.train.batch_size / statistics.median(times)
    row.peak_mib = peak_mib(device)
    row.loss = f"{losses[0]:.4g} -> {losses[-1]:.4g}" + (f" ({skipped} of {i + 1} steps skipped by the scaler)"
                                                         if skipped else "")
    if not all(math.isfinite(v) for v in losses):
        row.check = "NON-FINITE LOSS"
    elif i + 1 - skipped < 2 and device.type == "cpu":
        row.check = (f"ok: loss finite; {i + 1 - skipped} step(s) applied while the scaler lowered its scale to "
                     f"{scaler.get_scale():g}")
    elif not losses[-1] < losses[0]:
        row.check = "LOSS NOT DECREASING"
    return row


def infer_rows(s: Subject, device: torch.device, batches: list[int], runs: int) -> list[Row]:
    """Latency and throughput of each inference form at each batch size."""
    torch.manual_seed(0)
    base = s.task.build_model().to(device).eval()
    forms: dict[str, tuple[torch.nn.Module | None, str | None, bool]] = {
        "fp32": (base, None, False), "fp16 autocast": (base, "fp16", False),
        "channels-last": (copy.deepcopy(base).to(memory_format=CL), None, True)}
    try:
        fast = base.optimize_for_inference()  # a new module; base is left as it is
        forms["optimize_for_inference"] = (fast, None, False)
    except Exception as e:  # noqa: BLE001
        forms["optimize_for_inference"] = (None, one_line(e), False)
    rows = []
    for n in batches:
        batch = torch.utils.data.default_collate(s.infer_samples[:n])
        for form, (model, precision, cl) in forms.items():
            row = Row(s.name, f"infer {form}", n)
            if model is None:
                row.check = precision or "failed"
                rows.append(row)
                continue
            inputs = to_device(batch, device, cl)
            dtype = PRECISIONS[precision] if precision else None
            reset_peak(device)

            def run(model=model, inputs=inputs, dtype=dtype):
                with torch.inference_mode(), torch.autocast(device.type, dtype=dtype or torch.float32,
                                                            enabled=dtype is not None):
                    return s.call(model, inputs)
            try:
                out = run()
                for _ in range(2):
                    run()
                times = []
                for _ in range(runs):
                    sync(device)
                    t0 = time.perf_counter()
                    run()
                    sync(device)
                    times.append(time.perf_counter() - t0)
            except Exception as e:  # noqa: BLE001
                row.check = one_line(e)
                rows.append(row)
                continue
            med = statistics.median(times)
            row.ms, row.per_s, row.peak_mib = 1000 * med, n / med, peak_mib(device)
            if not torch.isfinite(out.float()).all():
                row.check = "NON-FINITE OUTPUT"
            rows.append(row)
    return rows


# ---- the launcher rows ---------------------------------------------------------------------------------------------


def sub_env(**extra: str) -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep),
               **extra)
    for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        env.pop(k, None)
    return env


def train_seg_argv(data: Path, size: tuple[int, int], args: argparse.Namespace, out: Path, device: str,
                   steps: int, *extra: str) -> list[str]:
    return ["train-seg", "--config", str(CONFIGS / "ssma_kitti.yaml"),
            *seg_overrides(data, size, args, size == KITTI_SIZE), f"train.output_dir={out}",
            f"train.steps={steps}", f"train.device={device}", "train.progress=false", "train.tensorboard=false",
            "train.val_every=0", "train.monitor=", "train.checkpoint_every=0", "train.log_every=1", *extra]


TORCHRUN = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "1"]


def launch_rows(data: Path, size: tuple[int, int], args: argparse.Namespace, work: Path, device: str) -> list[Row]:
    rows = []
    out = work / "torchrun"
    t0 = time.perf_counter()
    first = subprocess.run([*TORCHRUN, "-m", "depthseg", *train_seg_argv(data, size, args, out, device, 2),
                            "--stop-after", "1"], env=sub_env(), capture_output=True, text=True, timeout=900)
    second = subprocess.run([*TORCHRUN, "-m", "depthseg", *train_seg_argv(data, size, args, out, device, 2),
                             "--resume", "auto"], env=sub_env(), capture_output=True, text=True, timeout=900)
    row = Row("ssma", "torchrun train-seg: 1 step, stop, resume", "", 1000 * (time.perf_counter() - t0))
    run_json = out / "run.json"
    info = json.loads(run_json.read_text()) if run_json.is_file() else {}
    if first.returncode == 0 or "exitcode  : 3" not in first.stderr:
        row.check = f"--stop-after 1 did not pause (exit {first.returncode}): {_last_line(first)}"
    elif second.returncode != 0:
        row.check = f"--resume auto failed (exit {second.returncode}): {_last_line(second)}"
    elif (info.get("status"), info.get("step")) != ("completed", 2):
        row.check = f"run.json says {info.get('status')} at step {info.get('step')}, expected completed at 2"
    else:
        row.check = f"ok: paused at 1, resumed to 2, world size {info.get('world_size')}"
    rows.append(row)

    t0 = time.perf_counter()
    child = subprocess.run([*TORCHRUN, __file__, "--ddp-child", str(data), "--size",
                            str(ImageSize(width=size[1], height=size[0])),
                            *(["--backbone", args.backbone] if args.backbone else []),
                            *(["--width", str(args.width)] if args.width else []),
                            *(["--batch", str(args.batch)] if args.batch else [])],
                           env=sub_env(), capture_output=True, text=True, timeout=900)
    row = Row("ssma", "DDP step in a torchrun process group", "", 1000 * (time.perf_counter() - t0))
    result = _json_line(child.stdout)
    if child.returncode != 0 or result is None:
        row.check = f"exit {child.returncode}: {_last_line(child)}"
    else:
        row.loss = f"{result['loss']:.4g}"
        row.check = f"ok: {result['backend']}, world size {result['world']}" if math.isfinite(result["loss"]) else \
            "NON-FINITE LOSS"
    rows.append(row)

    runs = []
    t0 = time.perf_counter()
    for k in range(2):
        run = work / f"deterministic{k}"
        done = subprocess.run([sys.executable, "-m", "depthseg", *train_seg_argv(
            data, size, args, run, device, 3, "train.deterministic=true")], env=sub_env(), capture_output=True,
            text=True, timeout=900)
        runs.append((done, run))
    row = Row("ssma", "train.deterministic: two runs", "", 1000 * (time.perf_counter() - t0))
    bad = [d for d, _ in runs if d.returncode != 0]
    if bad:
        row.check = f"exit {bad[0].returncode}: {_last_line(bad[0])}"
    else:
        losses = [_losses(r) for _, r in runs]
        states = [torch.load(r / "checkpoints" / "last.pt", map_location="cpu", weights_only=True)["model"]
                  for _, r in runs]
        same_weights = all(torch.equal(states[0][k], states[1][k]) for k in states[0])
        row.loss = ", ".join(f"{v:.6g}" for v in losses[0])
        if not losses[0]:
            row.check = "no train/total logged"
        elif losses[0] != losses[1]:
            row.check = f"LOSSES DIFFER: {losses[0]} vs {losses[1]}"
        elif not same_weights:
            row.check = "losses identical, WEIGHTS DIFFER"
        else:
            row.check = "ok: losses and weights bit-identical"
    rows.append(row)
    return rows


def _last_line(done: subprocess.CompletedProcess) -> str:
    lines = [ln for ln in (done.stderr + done.stdout).splitlines() if ln.strip()]
    errors = [ln for ln in lines if "error" in ln.lower()]
    return (errors or lines or ["(no output)"])[-1].strip()[:200]


def _json_line(text: str) -> dict | None:
    for line in reversed(text.splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    return None


def _losses(run: Path) -> list[float]:
    with open(run / "scalars.csv", newline="") as f:
        return [float(r["value"]) for r in csv.DictReader(f) if r["name"] == "train/total"]


def ddp_child(args: argparse.Namespace) -> int:
    """Under torchrun: one SSMA training step in DistributedDataParallel over a process group of this one process."""
    import torch.distributed as dist
    from torch.nn.parallel import DistributedDataParallel

    device = torch.device("cuda", int(os.environ["LOCAL_RANK"])) if torch.cuda.is_available() else \
        torch.device("cpu")
    backend = "nccl" if device.type == "cuda" else "gloo"
    if device.type == "cuda":
        torch.cuda.set_device(device)
        dist.init_process_group(backend, device_id=device)
    else:
        dist.init_process_group(backend)
    try:
        size = parse_size(args.size)
        cfg = load_config(SegConfig, CONFIGS / "ssma_kitti.yaml",
                          seg_overrides(Path(args.ddp_child), size, args, size == KITTI_SIZE))
        task = SegmentationTask(cfg)
        train = task.train_dataset()
        np.random.seed(0)
        batch = torch.utils.data.default_collate([train[i % len(train)] for i in range(cfg.train.batch_size)])
        torch.manual_seed(0)
        model = task.build_model().to(device).train()
        ddp = DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)
        opt = build_optimizer(task.param_groups(model), cfg.train)
        loss = task.training_step(ddp, to_device(batch, device))["total"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        print(json.dumps({"loss": float(loss.detach()), "backend": dist.get_backend(),
                          "world": dist.get_world_size()}), flush=True)
    finally:
        dist.destroy_process_group()
    return 0


# ---- the table ------------------------------------------------------------------------------------------------------


def _f(v: float | None, fmt: str) -> str:
    return "" if v is None else format(v, fmt)


def print_table(rows: list[Row], device_name: str) -> None:
    print(f"\ngpu-check on {device_name}")
    print("| model | row | batch | ms | images/s | peak MiB | loss | check |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r.model} | {r.row} | {r.batch} | {_f(r.ms, '.1f')} | {_f(r.per_s, '.1f')} | "
              f"{_f(r.peak_mib, '.0f')} | {r.loss} | {r.check} |")


def parse_size(text: str) -> tuple[int, int]:
    """``kitti`` or ``WIDTHxHEIGHT`` -> ``(height, width)``."""
    if text == "kitti":
        return KITTI_SIZE
    try:
        size = parse_image_size(text)
    except DepthsegError as e:
        raise SystemExit(f"gpu_check: {e} (or kitti)") from None
    if size.width < 64 or size.height < 32:
        raise SystemExit(f"gpu_check: --size {text}: at least 64x32")
    return size.hw


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", default=None,
                   help=f"frames of the world, {SIZE_HELP}, or kitti (1242x375, the configs' crops; the default "
                        f"with CUDA, else {CPU_DEFAULTS['size']})")
    p.add_argument("--steps", type=int, default=8, help="training steps a row (the first two untimed; default 8)")
    p.add_argument("--runs", type=int, default=None, help="timed inference calls a row after 3 warm-up calls "
                                                           f"(default 10; CPU {CPU_DEFAULTS['runs']})")
    p.add_argument("--backbone", default=None, help="replace the configs' ResNet-50 (CPU default "
                                                     f"{CPU_DEFAULTS['backbone']})")
    p.add_argument("--width", type=float, default=None,
                   help=f"replace the configs' model.width (CPU default {CPU_DEFAULTS['width']})")
    p.add_argument("--batch", type=int, default=None,
                   help=f"replace the configs' training batch size (CPU default {CPU_DEFAULTS['batch']})")
    p.add_argument("--infer-batches", default=None,
                   help=f"inference batch sizes (default 1,8; CPU {CPU_DEFAULTS['infer_batches']})")
    p.add_argument("--models", default=",".join(MODELS), help="subset of scadc,adapnet,ssma")
    p.add_argument("--rows", default=",".join(ROWS), help="subset of train,infer,launch (launch: torchrun, DDP, "
                                                          "train.deterministic)")
    p.add_argument("--compile", dest="compile", action="store_true", default=None,
                   help="try torch.compile also on the CPU")
    p.add_argument("--no-compile", dest="compile", action="store_false", help="skip the torch.compile rows")
    p.add_argument("--keep", type=Path, default=None, help="build the world and runs here and keep them")
    p.add_argument("--ddp-child", help=argparse.SUPPRESS)
    _machine.add_arguments(p)
    args = p.parse_args()
    cuda = torch.cuda.is_available()
    defaults = GPU_DEFAULTS if cuda else CPU_DEFAULTS
    for key, value in defaults.items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    args.infer_batches = [int(v) for v in str(args.infer_batches).split(",")]
    args.models, args.rows = [m for m in args.models.split(",") if m], [r for r in args.rows.split(",") if r]
    for key, valid in (("models", MODELS), ("rows", ROWS)):
        unknown = sorted(set(getattr(args, key)) - set(valid))
        if unknown:
            p.error(f"--{key}: unknown {', '.join(unknown)} (valid: {', '.join(valid)})")
    if args.ddp_child:
        return ddp_child(args)
    size = parse_size(args.size)
    if cuda:
        device = torch.device("cuda")
        name = f"{torch.cuda.get_device_name(0)} (CUDA {torch.version.cuda}, torch {torch.__version__})"
        _machine.start(args, "gpu_check", note=f"GPU {name}")
    else:
        device = torch.device("cpu")
        name = f"CPU ({_machine.cpu_model()}, torch {torch.__version__})"
        print(f"gpu-check: no CUDA device (torch {torch.__version__}, built for CUDA {torch.version.cuda}): the GPU "
              f"rows cannot run; running the CPU rows at {size[1]}x{size[0]}, {args.backbone or 'resnet50'} width "
              f"{args.width or 1}, batch {args.batch} (their timings check the code path, they are not figures)",
              flush=True)
        _machine.start(args, "gpu_check", timed=False, note="CPU rows: a check of the code path")
    compile_rows = args.compile if args.compile is not None else cuda
    work = args.keep or Path(tempfile.mkdtemp(prefix="gpu_check_"))
    work.mkdir(parents=True, exist_ok=True)
    rows: list[Row] = []
    try:
        t0 = time.perf_counter()
        data = build_world(work, size, workers=min(8, os.cpu_count() or 1) if cuda else 1)
        print(f"world: {data} in {time.perf_counter() - t0:.0f} s", flush=True)
        for s in subjects(data, size, args) if {"train", "infer"} & set(args.rows) else ():
            if "infer" in args.rows:
                rows += infer_rows(s, device, args.infer_batches, args.runs)
                print(f"  {s.name}: inference rows done", flush=True)
            if "train" not in args.rows:
                continue
            for label, precision, cl in (("fp32", "fp32", False), ("bf16 autocast", "bf16", False),
                                         ("fp16 autocast + GradScaler", "fp16", False),
                                         ("fp32 channels-last", "fp32", True)):
                rows.append(train_row(s, device, label, precision, cl, False, args.steps))
                print(f"  {rows[-1]}", flush=True)
            if compile_rows:
                rows.append(train_row(s, device, "torch.compile fp32", "fp32", False, True, max(args.steps, 4)))
            else:
                rows.append(Row(s.name, "train torch.compile", check="not tried on the CPU (minutes of compilation;"
                                                                      " --compile tries it)"
                                if not cuda else "skipped (--no-compile)"))
            print(f"  {rows[-1]}", flush=True)
        if "launch" in args.rows:
            rows += launch_rows(data, size, args, work, "cuda" if cuda else "cpu")
    finally:
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)
    print_table(rows, name)
    failed = [r for r in rows if r.failed]
    if failed:
        print(f"gpu-check: {len(failed)} row(s) failed: " + "; ".join(f"{r.model} {r.row}: {r.check}" for r in failed))
        return 1
    print("gpu-check: every row ok")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
