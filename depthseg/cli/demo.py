"""Run the pipeline end to end on the synthetic default world, with the same commands a user runs on KITTI:

  1. depthseg synth            a synthetic world in KITTI's on-disk layout (raw, semantics, depth completion)
  2. depthseg match-raw        KITTI Semantics x KITTI Raw -> RGB-D dataset with a train/val split
  3. depthseg depth            stereo (sgbm) and lidar completion (ipbasic) depth maps
  4. depthseg evaluate-depth   both sources against full-frame and lidar ground truth: whole, lower, upper scene

Everything goes under --out; each step prints the command it runs.
"""

from __future__ import annotations

import argparse
import shlex
import shutil
from pathlib import Path

from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_json

HELP = "run synth -> match-raw -> depth -> evaluate-depth on a synthetic world"
MARKER = "demo.json"  # marks a folder the demo wrote, the only kind --overwrite replaces


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("demo_out"), help="demo folder (default demo_out)")
    # the world: 25 drives give match-raw's 6:1 drive split 4 validation drives; every frame but a drive's last is
    # labelled (275 frames); a third of KITTI's size renders in about 34 s of CPU (bench/bench_synth_world.py)
    p.add_argument("--drives", type=int, default=25, help="synthetic drives (default 25)")
    p.add_argument("--frames-per-drive", type=int, default=12, help="frames a drive (default 12)")
    p.add_argument("--size", default="414x125", help="image WIDTHxHEIGHT (default 414x125, a third of KITTI's)")
    p.add_argument("--semantics-every", type=int, default=1,
                   help="one frame in N of the world is labelled (default 1: every frame with a next one)")
    p.add_argument("--seed", type=int, default=0, help="seed of the world and the split (default 0)")
    p.add_argument("--workers", type=int, default=2, help="worker processes for the heavy steps (default 2)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing demo folder")


def steps(args: argparse.Namespace) -> list[list[str]]:
    """The demo's commands, as argument lists of ``depthseg``."""
    world, data = args.out / "world", args.out / "rgbd"
    w = str(world)
    return [
        ["synth", "--out", w, "--drives", str(args.drives), "--frames-per-drive", str(args.frames_per_drive),
         "--size", args.size, "--seed", str(args.seed), "--semantics-every", str(args.semantics_every),
         "--workers", str(args.workers)],
        ["match-raw", "--semantics", f"{w}/data_semantics", "--raw", f"{w}/raw",
         "--mapping", f"{w}/devkit/mapping/train_mapping.txt", "--out", str(data), "--seed", str(args.seed),
         "--depth-annotated", f"{w}/data_depth_annotated", "--dense-depth", f"{w}/dense_depth",
         "--workers", str(args.workers)],
        ["depth", "--data", str(data), "--source", "sgbm", "--workers", str(args.workers)],
        ["depth", "--data", str(data), "--source", "ipbasic", "--workers", str(args.workers)],
        ["evaluate-depth", "--data", str(data), "--source", "sgbm", "--source", "ipbasic", "--gt", "dense",
         "--split", "all"],
        ["evaluate-depth", "--data", str(data), "--source", "sgbm", "--source", "ipbasic", "--gt", "groundtruth",
         "--split", "all"],
    ]


def run(args: argparse.Namespace) -> int:
    from depthseg.cli import main  # the same entry point a user types

    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise DepthsegError(f"{out}: demo path exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not args.overwrite:
            raise DepthsegError(f"{out}: demo folder exists and is not empty; pass --overwrite to replace it")
        if not (out / MARKER).is_file():
            raise DepthsegError(f"{out}: not a demo folder (no {MARKER}); refusing to replace it even with "
                                f"--overwrite")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / MARKER, {"command": "depthseg demo", "steps": [["depthseg", *a] for a in steps(args)]})
    for i, argv in enumerate(steps(args), start=1):
        print(f"\n[demo {i}/{len(steps(args))}] depthseg {shlex.join(argv)}", flush=True)
        status = main(argv)
        if status != 0:
            raise DepthsegError(f"step {i} (depthseg {argv[0]}) failed with exit status {status}")
    print(f"\ndemo finished: dataset in {out / 'rgbd'}, depth results and figures in {out / 'rgbd' / 'eval'}")
    return 0
