"""Turn KITTI Depth Completion into the dataset layout match-raw writes (ids <drive>_<frame>, e.g.
2011_09_26_drive_0001_sync_0000000005): velodyne_raw/ and groundtruth/ from Depth Completion, image_2/, image_3/ and
calib/ from KITTI raw, splits/{train,val}.txt from Depth Completion's own train/val (or, with --selection, the
1,000 cropped frames of depth_selection/val_selection_cropped with their own intrinsics as val),
splits/val_drives.txt and manifest.json. Files are hard-linked (symlinked where that fails), --copy copies.
The synthetic world (depthseg synth) imports the same way, --dense-depth adding its full-frame ground truth.

example:
  depthseg import-dc --velodyne data_depth_velodyne --annotated data_depth_annotated --raw kitti_raw --out kitti_dc
  depthseg import-dc --velodyne synth_kitti/data_depth_velodyne --annotated synth_kitti/data_depth_annotated \\
      --raw synth_kitti/raw --dense-depth synth_kitti/dense_depth --out synth_dc
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from depthseg.data.import_dc import ImportOptions, format_summary, import_dc
from depthseg.parallel import check_workers

HELP = "import KITTI Depth Completion (or the synthetic world's) into the dataset layout"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--velodyne", type=Path, required=True, help="KITTI Depth Completion data_depth_velodyne folder")
    p.add_argument("--annotated", type=Path, required=True, help="KITTI Depth Completion data_depth_annotated folder")
    p.add_argument("--raw", type=Path, required=True, help="KITTI raw root holding <date>/<date>_drive_NNNN_sync")
    p.add_argument("--out", type=Path, required=True, help="output dataset folder (must be new or empty)")
    p.add_argument("--selection", type=Path, default=None,
                   help="depth_selection/val_selection_cropped: its frames (cropped, own intrinsics) form val "
                        "instead of Depth Completion's val drives")
    p.add_argument("--dense-depth", type=Path, default=None,
                   help="full-frame ground truth <DIR>/<drive>/image_02/<frame>.png (the synthetic world's "
                        "dense_depth) -> OUT/dense/")
    p.add_argument("--right-lidar", action="store_true",
                   help="also take Depth Completion's image_03 sparse maps -> OUT/velodyne_raw_right/")
    p.add_argument("--copy", action="store_true", help="copy files instead of hard-linking (or symlinking) them")
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes (default 1)")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier dataset in --out (only once finished)")
    p.add_argument("--strict", action="store_true", help="stop with an error at the first frame that fails")


def run(args: argparse.Namespace) -> int:
    check_workers(args.workers)
    opts = ImportOptions(
        velodyne=args.velodyne, annotated=args.annotated, raw=args.raw, out=args.out, selection=args.selection,
        dense_depth=args.dense_depth, right_lidar=args.right_lidar, link="copy" if args.copy else "link",
        overwrite=args.overwrite, workers=args.workers, strict=args.strict)
    print(format_summary(import_dc(opts, argv=sys.argv)))
    return 0
