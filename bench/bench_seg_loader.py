"""Segmentation data loading against training-step consumption, and the training step time of each CPU preset.

    python bench/bench_seg_loader.py [--data runs/demo/rgbd] [--steps 8] [--samples 24] [--threads 2]

For each synthetic-world preset (configs/adapnet_rgb_synth.yaml, adapnet_depth_synth.yaml, ssma_synth.yaml) it
prints:

* the loader's samples a second with the training augmentation (image and label reading, IP-Basic hole filling,
  scale / crop / flip / colour jitter, the depth encoding), one process, then through a DataLoader with the
  preset's ``train.workers``;
* the median training step (forward, loss, backward, Adam step) at the preset's batch size and crop, and the
  samples a second it consumes;
* their ratio (target: the loader delivers at least 3x what the step consumes, so data never starves the model).

The two are measured one after the other, each with the machine to itself as far as the shared machine allows
(wall-clock medians; the load average is printed). The data is the synthetic world of ``make demo``
(``depthseg demo``); without it the script says so and exits 0.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import _machine  # noqa: E402

from depthseg.engine.config import load_config  # noqa: E402
from depthseg.engine.seeding import worker_init_fn  # noqa: E402
from depthseg.segmentation.config import SegConfig  # noqa: E402
from depthseg.segmentation.tasks import SegmentationTask  # noqa: E402

PRESETS = ("adapnet_rgb_synth", "adapnet_depth_synth", "ssma_synth")


def loader_rate(dataset, workers: int, samples: int, batch: int) -> tuple[float, float, float]:
    """Samples a second: (one process by the wall clock, one process by its CPU time, DataLoader with ``workers``)."""
    n = min(samples, len(dataset))
    np.random.seed(0)
    dataset[0]
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(samples):
        dataset[i % n]
    single, single_cpu = samples / (time.perf_counter() - t0), samples / (time.process_time() - c0)
    if workers == 0:
        return single, single_cpu, single
    index = list(range(n)) * (samples // n + 1)
    subset = torch.utils.data.Subset(dataset, index[: samples + batch * workers])
    loader = torch.utils.data.DataLoader(subset, batch_size=batch, num_workers=workers, worker_init_fn=worker_init_fn)
    it = iter(loader)
    next(it)  # workers started, first batches in flight
    t0 = time.perf_counter()
    count = 0
    for b in it:
        count += len(b["label"])
    return single, single_cpu, count / (time.perf_counter() - t0)


def step_time(task: SegmentationTask, cfg: SegConfig, dataset, steps: int) -> tuple[float, float]:
    """Median (wall-clock seconds, CPU seconds of all threads) of a training step at the preset's batch size."""
    model = task.build_model().train()
    params = [p for g in task.param_groups(model) for p in g["params"]]
    opt = torch.optim.Adam(params, lr=cfg.train.lr)
    bs = cfg.train.batch_size
    batch = torch.utils.data.default_collate([dataset[i % len(dataset)] for i in range(bs)])
    times, cpu = [], []
    for i in range(steps + 2):
        t0, c0 = time.perf_counter(), time.process_time()
        loss = task.training_step(model, batch)["total"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if i >= 2:
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    return float(np.median(times)), float(np.median(cpu))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=REPO / "runs" / "demo" / "rgbd")
    p.add_argument("--steps", type=int, default=8)
    p.add_argument("--samples", type=int, default=24)
    p.add_argument("--threads", type=int, default=2, help="torch threads of the training step")
    _machine.add_arguments(p)
    args = p.parse_args()
    if not (args.data / "splits" / "train.txt").is_file():
        print(f"bench_seg_loader: no dataset at {args.data}; make one with `depthseg demo` "
              f"(or pass --data): skipped")
        return 0
    torch.set_num_threads(args.threads)
    _machine.start(args, "bench_seg_loader")
    print(f"segmentation loader vs training step, data {args.data}, {args.threads} torch threads, "
          f"load average {os.getloadavg()[0]:.1f}")
    print("  wall: wall-clock seconds; cpu: CPU seconds (all threads of the process), the figure to trust when other")
    print("  processes share the cores; ratio (cpu) = loader samples per CPU second / step samples per CPU second")
    print(f"  {'preset':20s} {'crop':>8s} {'bs':>3s} {'step wall':>9s} {'step cpu':>9s} {'loader/s':>9s} "
          f"{'loader/cpu s':>12s} {'workers/s':>13s} {'ratio':>6s} {'ratio(cpu)':>10s}")
    for name in PRESETS:
        overrides = [f"data.root={args.data}"]
        if name == "ssma_synth":  # the bench needs no trained experts
            overrides += ["fusion.rgb_checkpoint=", "fusion.depth_checkpoint="]
        cfg = load_config(SegConfig, REPO / "configs" / f"{name}.yaml", overrides)
        task = SegmentationTask(cfg)
        dataset = task.train_dataset()
        bs = cfg.train.batch_size
        seconds, cpu = step_time(task, cfg, dataset, args.steps)
        single, single_cpu, pooled = loader_rate(dataset, cfg.train.workers, args.samples, bs)
        ratio, ratio_cpu = pooled / (bs / seconds), single_cpu / (bs / cpu)
        crop = "x".join(map(str, cfg.augment.crop))
        print(f"  {name:20s} {crop:>8s} {bs:3d} {seconds:9.3f} {cpu:9.3f} {single:9.1f} {single_cpu:12.1f} "
              f"{pooled:9.1f} ({cfg.train.workers}) {ratio:6.1f} {ratio_cpu:10.1f}"
              f"{'' if ratio_cpu >= 3 else '  BELOW 3x'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
