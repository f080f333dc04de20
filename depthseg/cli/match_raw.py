"""Match KITTI Semantics frames to KITTI Raw (lidar, right image, calibration) through the devkit mapping and
write an RGB-D dataset with a train/val (and optionally test) split.

example:
  depthseg match-raw --semantics data_semantics --raw kitti_raw \\
      --mapping devkit/mapping/train_mapping.txt --out kitti_rgbd
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from depthseg.data.match_raw import MatchOptions, format_summary, match_raw
from depthseg.data.splits import parse_drive_list, parse_ratio
from depthseg.errors import DepthsegError
from depthseg.parallel import check_workers

HELP = "match KITTI Semantics to KITTI Raw and write an RGB-D dataset"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--semantics", type=Path, required=True, help="KITTI data_semantics folder (or its training/)")
    p.add_argument("--raw", type=Path, required=True, help="KITTI raw root holding <date>/<date>_drive_NNNN_sync")
    p.add_argument("--mapping", type=Path, required=True, help="stereo/flow 2015 devkit mapping/train_mapping.txt")
    p.add_argument("--out", type=Path, required=True, help="output dataset folder (must be new or empty)")
    p.add_argument("--seed", type=int, default=0, help="seed of the train/val split (default 0)")
    p.add_argument("--split-by", choices=("drive", "frame", "dc"), default="drive",
                   help="drive: no drive in both splits (default); frame: plain random split as in the paper; "
                        "dc: KITTI Depth Completion's validation drives (from --depth-annotated's val/ folder, "
                        "else the published 13) go to val first, then whole drives up to --ratio")
    p.add_argument("--ratio", default="6:1", metavar="TRAIN:VAL[:TEST]",
                   help="split ratio (default 6:1, no test split as in the paper); a TEST part above 0 also writes "
                        "a test split of whole drives, chosen before val (with --split-by frame: of frames)")
    p.add_argument("--val-drives", default=None, metavar="LIST",
                   help="exactly these drives form val: comma-separated (2011_09_26_drive_0005_sync,...) or @FILE "
                        "with one a line")
    p.add_argument("--test-drives", default=None, metavar="LIST",
                   help="exactly these drives form a test split (as --val-drives; with --ratio TRAIN:VAL)")
    p.add_argument("--folds", type=int, default=0, metavar="K",
                   help="also write K drive-grouped folds to splits/fold_<k>/{train,val}.txt (k = 0..K-1): with a "
                        "test split over the train drives only (cross-fitting: fold_<k>/train never holds fold k's, "
                        "val or test drives), else over the train and val drives")
    p.add_argument("--depth-annotated", type=Path, default=None,
                   help="KITTI Depth Completion data_depth_annotated folder: copy its ground truth when present")
    p.add_argument("--dense-depth", type=Path, default=None,
                   help="full-frame ground truth <DIR>/<drive>/image_02/<frame>.png (the synthetic world's "
                        "dense_depth): copied to OUT/dense/")
    p.add_argument("--right-lidar", action="store_true", help="also write the right camera's sparse depth")
    p.add_argument("--max-image-diff", type=float, default=2.0,
                   help="largest mean |semantics image - raw image_02| (0..255) still called the same picture "
                        "(default 2)")
    p.add_argument("--min-x", type=float, default=0.0,
                   help="drop lidar points with Velodyne x below this, metres (default 0; KITTI's demo uses 5)")
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes (default 1)")
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty --out (only once finished)")
    p.add_argument("--strict", action="store_true", help="stop with an error at the first frame that fails")


def run(args: argparse.Namespace) -> int:
    check_workers(args.workers)
    if args.max_image_diff < 0:
        raise DepthsegError(f"--max-image-diff {args.max_image_diff}: must not be negative")
    opts = MatchOptions(
        semantics=args.semantics, raw=args.raw, mapping=args.mapping, out=args.out, seed=args.seed,
        split_by=args.split_by, ratio=parse_ratio(args.ratio), depth_annotated=args.depth_annotated,
        dense_depth=args.dense_depth,
        right_lidar=args.right_lidar, overwrite=args.overwrite, workers=args.workers, strict=args.strict,
        max_image_diff=args.max_image_diff, min_x=args.min_x,
        val_drives=tuple(parse_drive_list(args.val_drives)) if args.val_drives else (), folds=args.folds,
        test_drives=tuple(parse_drive_list(args.test_drives, "--test-drives")) if args.test_drives else (),
    )
    manifest = match_raw(opts, argv=sys.argv)
    print(format_summary(manifest))
    return 0
