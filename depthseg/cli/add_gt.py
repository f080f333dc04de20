"""Add ground truth to an existing dataset (a match-raw output) without touching anything else in it: its depth/
maps, splits and evaluations stay. Each frame's map is found through the manifest's raw date/drive/frame and checked
(16-bit, the frame's size); DATA/groundtruth/ (or DATA/dense/) is staged and renamed into place. An existing
ground-truth folder is refused unless --overwrite, which replaces that folder only.

example:
  depthseg add-gt --data kitti_rgbd --depth-annotated data_depth_annotated
  depthseg add-gt --data synth_rgbd --dense-depth synth_kitti/dense_depth
"""

from __future__ import annotations

import argparse
from pathlib import Path

from depthseg.data.add_gt import add_ground_truth, format_result
from depthseg.errors import DepthsegError

HELP = "add ground truth (groundtruth/ or dense/) to an existing dataset, keeping its depth maps"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, required=True, help="dataset folder written by match-raw")
    p.add_argument("--depth-annotated", type=Path, default=None,
                   help="KITTI Depth Completion data_depth_annotated folder -> DATA/groundtruth/")
    p.add_argument("--dense-depth", type=Path, default=None,
                   help="full-frame ground truth <DIR>/<drive>/image_02/<frame>.png -> DATA/dense/")
    p.add_argument("--overwrite", action="store_true", help="replace an existing DATA/groundtruth/ (or dense/)")
    p.add_argument("--strict", action="store_true", help="stop with an error at the first unusable map")


def run(args: argparse.Namespace) -> int:
    kinds = [(k, v) for k, v in (("groundtruth", args.depth_annotated), ("dense", args.dense_depth)) if v is not None]
    if not kinds:
        raise DepthsegError("nothing to add: give --depth-annotated DIR and/or --dense-depth DIR")
    for kind, source in kinds:
        print(format_result(add_ground_truth(args.data, kind, source, overwrite=args.overwrite, strict=args.strict)))
    return 0
