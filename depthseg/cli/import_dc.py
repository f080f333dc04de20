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
import re
import sys
from pathlib import Path

from depthseg.data.import_dc import ImportOptions, format_summary, import_dc
from depthseg.errors import DepthsegError
from depthseg.parallel import check_workers

DRIVE_NAME = re.compile(r"\d{4}_\d{2}_\d{2}_drive_\d{4}_sync")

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
    p.add_argument("--holdout-drives", type=Path, default=None, metavar="FILE",
                   help="drives a depth network must not train on, one a line (e.g. the segmentation dataset's "
                        "splits/val_drives.txt, its held-out val and test drives): added to splits/val_drives.txt, "
                        "which train-depth excludes")


def read_drive_list(path: Path) -> tuple[str, ...]:
    """Drive names of a file, one a line (``<date>_drive_NNNN_sync``)."""
    try:
        names = [ln.strip() for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip()]
    except OSError as e:
        raise DepthsegError(f"{path}: cannot read the drive list ({e.strerror})") from None
    bad = [n for n in names if not DRIVE_NAME.fullmatch(n)]
    if bad:
        raise DepthsegError(f"{path}: not a drive name (<date>_drive_NNNN_sync): {bad[0]!r}")
    return tuple(names)


def run(args: argparse.Namespace) -> int:
    check_workers(args.workers)
    opts = ImportOptions(
        velodyne=args.velodyne, annotated=args.annotated, raw=args.raw, out=args.out, selection=args.selection,
        dense_depth=args.dense_depth, right_lidar=args.right_lidar, link="copy" if args.copy else "link",
        overwrite=args.overwrite, workers=args.workers, strict=args.strict,
        holdout_drives=read_drive_list(args.holdout_drives) if args.holdout_drives else ())
    print(format_summary(import_dc(opts, argv=sys.argv)))
    return 0
