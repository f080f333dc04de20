"""Benchmark of the synthetic world the demo uses: how long it takes to render, frames a second, labelled
frames, the validation drives of match-raw's drive split, and per-class pixel shares (whole image and upper
scene, above each column's top lidar return).

usage: python bench/bench_synth_world.py [--drives D] [--frames-per-drive N] [--size WxH] [--semantics-every K]
                                         [--workers W] [--ratio 6:1] [--seed 0]

Defaults are the world of ``depthseg demo`` (its --drives, --frames-per-drive, --size, --semantics-every and
--workers) and match-raw's default split (by drive, ratio 6:1, seed 0).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import _machine  # noqa: E402

from depthseg.cli import demo  # noqa: E402
from depthseg.cli.synth import parse_size  # noqa: E402
from depthseg.data.splits import parse_ratio, split_by_drive  # noqa: E402
from depthseg.io.mapping import read_train_mapping  # noqa: E402
from depthseg.synth.world import SynthOptions, synthesize  # noqa: E402


def main() -> int:
    defaults = argparse.ArgumentParser()
    demo.add_arguments(defaults)
    d = defaults.parse_args([])
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--drives", type=int, default=d.drives)
    p.add_argument("--frames-per-drive", type=int, default=d.frames_per_drive)
    p.add_argument("--size", default=d.size)
    p.add_argument("--semantics-every", type=int, default=getattr(d, "semantics_every", 4))
    p.add_argument("--workers", type=int, default=d.workers)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--ratio", default="6:1", help="match-raw's train:val ratio (default 6:1, match-raw's)")
    _machine.add_arguments(p)
    args = p.parse_args()
    _machine.start(args, "bench_synth_world")
    opts = dict(drives=args.drives, frames_per_drive=args.frames_per_drive, seed=args.seed,
                size=parse_size(args.size), semantics_every=args.semantics_every, workers=args.workers)
    tmp = Path(tempfile.mkdtemp(prefix="bench_synth_world_"))
    try:
        cpu0, t0 = os.times(), time.perf_counter()
        summary = synthesize(SynthOptions(out=tmp / "world", **opts))
        seconds, cpu1 = time.perf_counter() - t0, os.times()
        lines = read_train_mapping(tmp / "world" / "devkit" / "mapping" / "train_mapping.txt")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    cpu = (cpu1.user + cpu1.system + cpu1.children_user + cpu1.children_system
           - cpu0.user - cpu0.system - cpu0.children_user - cpu0.children_system)
    groups: dict[str, list[str]] = defaultdict(list)
    for line in lines:
        if line.ref is not None:
            groups[line.ref.drive].append(line.image_id)
    train, val = split_by_drive(groups, parse_ratio(args.ratio), args.seed)
    val_drives = sorted({drive for drive, ids in groups.items() if set(ids) & set(val)})
    published = args.drives * args.frames_per_drive
    hidden = summary["empty_mapping_lines"]
    print(f"world: {args.drives} drives x {args.frames_per_drive} frames, {args.size}, semantics every "
          f"{args.semantics_every}, seed {args.seed}, {args.workers} worker(s), {os.cpu_count()} CPUs")
    print(f"render: {seconds:.1f} s wall, {cpu:.1f} s CPU; {published} published frames "
          f"({published / seconds:.2f} frames/s) + {hidden} semantics-only frames of the unpublished drive")
    print(f"labelled frames: {len(train) + len(val)} in raw drives ({summary['mapping_lines']} mapping lines, "
          f"{hidden} empty)")
    print(f"match-raw split by drive {args.ratio} (seed {args.seed}): train {len(train)} frames in "
          f"{len(groups) - len(val_drives)} drives, val {len(val)} frames in {len(val_drives)} drives")
    classes = [len(d["label_ids"]) for d in summary["drives"]]
    print(f"label ids seen in a drive's left images: {min(classes)} to {max(classes)}")
    shares = summary["class_shares"]
    print(f"class pixel shares over {shares['frames']} labelled frames: whole image | upper scene")
    for name, share in sorted(shares["all"].items(), key=lambda kv: -kv[1]):
        print(f"  {name:<14} {share * 100:5.1f} % | {shares['upper'].get(name, 0.0) * 100:5.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
