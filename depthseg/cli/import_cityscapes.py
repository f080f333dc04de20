"""Import Cityscapes (leftImg8bit, gtFine, disparity, camera) into the dataset layout that train-seg reads: train ids
from the label ids, K and baseline from each frame's camera JSON, depth from disparity in depth/cityscapes/.

examples:
  depthseg import-cityscapes --root /data/cityscapes --out cs_rgbd
  depthseg import-cityscapes --root /data/cityscapes --out cs_rgbd_768 --width 768   # the paper's 768x384
"""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "turn Cityscapes RGB-D (images, fine labels, disparity, cameras) into the dataset layout"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--root", type=Path, required=True, help="Cityscapes root (holding leftImg8bit/, gtFine/, ...)")
    p.add_argument("--out", type=Path, required=True, help="output dataset folder")
    p.add_argument("--splits", default="train,val", help="comma-separated splits (default train,val)")
    p.add_argument("--width", type=int, default=0, help="resize to this width (0 = keep 2048)")
    p.add_argument("--max-depth", type=float, default=300.0, help="drop depth beyond this, metres (default 300)")
    p.add_argument("--limit", type=int, default=0, help="at most N frames a split (0 = all)")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier import-cityscapes output")


def run(args: argparse.Namespace) -> int:
    from depthseg.data.cityscapes import import_cityscapes
    from depthseg.errors import DepthsegError

    if args.width < 0 or args.limit < 0 or args.max_depth <= 0:
        raise DepthsegError("--width and --limit must be >= 0 and --max-depth > 0")
    splits = [s.strip() for s in args.splits.split(",") if s.strip()]
    counts = import_cityscapes(args.root, args.out, splits, width=args.width, max_depth=args.max_depth,
                               limit=args.limit, overwrite=args.overwrite)
    print(f"import-cityscapes: {', '.join(f'{n} {s}' for s, n in counts.items())} frames -> {args.out} "
          f"(depth source 'cityscapes')")
    return 0
