"""Generate a synthetic driving world in KITTI's on-disk layout: raw drives (stereo pair, Velodyne scans,
calibration, timestamps), KITTI Semantics frames with the devkit mapping, KITTI Depth Completion inputs and
ground truth, and full-frame ground-truth depth. Every tool that reads KITTI reads it unchanged.

example:
  depthseg synth --out synth_kitti --drives 3 --frames-per-drive 20 --seed 0
  depthseg match-raw --semantics synth_kitti/data_semantics --raw synth_kitti/raw \\
      --mapping synth_kitti/devkit/mapping/train_mapping.txt --out synth_rgbd
"""

from __future__ import annotations

import argparse
from pathlib import Path

from depthseg.geometry.image_size import SIZE_HELP, ImageSize
from depthseg.geometry.image_size import parse_size as _parse_size
from depthseg.synth.world import SynthOptions, summary_text, synthesize

HELP = "generate a synthetic KITTI-layout driving world (raw, semantics, depth completion)"


def parse_size(text: str) -> ImageSize:
    """``"1242x375"`` -> ``ImageSize(width=1242, height=375)`` (both at least 16)."""
    return _parse_size(text, "--size", minimum=16)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, help="output folder (must be new or empty)")
    p.add_argument("--drives", type=int, default=3, help="number of drives (default 3)")
    p.add_argument("--frames-per-drive", type=int, default=20, help="frames of each drive at 10 Hz (default 20)")
    p.add_argument("--seed", type=int, default=0, help="seed of the world (default 0)")
    p.add_argument("--size", default="1242x375", metavar="WxH",
                   help=f"image size, {SIZE_HELP} (the default; intrinsics are scaled to it)")
    p.add_argument("--semantics-every", type=int, default=4, metavar="N",
                   help="about one frame in N becomes a KITTI Semantics frame (default 4; 1 = every frame but "
                        "each drive's last, whose next frame the devkit's _11 image needs)")
    p.add_argument("--lidar-gt", choices=("kitti", "every"), default="kitti",
                   help="frames with a projected scan and accumulated ground truth (data_depth_velodyne, "
                        "data_depth_annotated): kitti = 5..n-6 of a drive, as KITTI Depth Completion (default); "
                        "every = all frames, from the scans within 5 frames, clipped at the drive's ends")
    p.add_argument("--date", default="2011_09_26", help="recording date folder name (default 2011_09_26)")
    p.add_argument("--workers", type=int, default=1,
                   help="processes rendering drives in parallel (default 1; the world is the same for any number)")
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty --out (only once finished)")


def run(args: argparse.Namespace) -> int:
    opts = SynthOptions(out=args.out, drives=args.drives, frames_per_drive=args.frames_per_drive, seed=args.seed,
                        size=tuple(parse_size(args.size)), date=args.date, semantics_every=args.semantics_every,
                        overwrite=args.overwrite, workers=args.workers, lidar_gt=args.lidar_gt)
    summary = synthesize(opts)
    print(summary_text(summary, args.out))
    return 0
