"""Score depth sources against a dataset's ground truth: print a table (KITTI and SCADC conventions; all, lower
and upper scene), write metrics.json and PNG figures (depth and error maps on one colour scale, sources side by
side) into --out (default DATA/eval/depth/<split>-<gt>, with -fill for --holes fill). Existing results are kept
unless --overwrite.

Errors are over the pixels with an estimate, and completeness (share of gt pixels with an estimate) stands beside
them (--holes skip, the default). KITTI's leaderboards score every gt pixel of a map whose holes they fill by
background interpolation: --holes fill does that before scoring.

example:
  depthseg evaluate-depth --data kitti_rgbd --source sgbm --source ipbasic --split val
  depthseg evaluate-depth --data synth_rgbd --source sgbm --gt dense   # upper-scene completeness
  depthseg evaluate-depth --data kitti_rgbd --source sgbm --holes fill  # KITTI-benchmark style
"""

from __future__ import annotations

import argparse
from pathlib import Path

from depthseg.data.layout import SPLITS, DatasetLayout
from depthseg.depth.evaluate import (
    GT_FOLDERS,
    HOLES,
    check_sources,
    evaluate_depth,
    fill_holes,
    format_table,
    frame_calib,
    gt_path,
    to_json,
)
from depthseg.depth.generate import dataset_frames
from depthseg.depth.registry import build_source
from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_json, atomic_write_text
from depthseg.io.depth_png import read_depth_png
from depthseg.io.images import read_rgb

HELP = "score depth maps against ground truth: table, metrics.json, figures"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, required=True, help="dataset folder written by match-raw")
    p.add_argument("--source", action="append", required=True,
                   help="a folder name under DATA/depth/ or the source spec that wrote it (repeat for several)")
    p.add_argument("--gt", choices=tuple(GT_FOLDERS), default="groundtruth",
                   help="groundtruth: KITTI semi-dense lidar ground truth (default); dense: full-frame maps")
    p.add_argument("--split", choices=("all", *SPLITS), default="val", help="frames to score (default val)")
    p.add_argument("--holes", choices=HOLES, default="skip",
                   help="skip: errors over pixels with an estimate, completeness beside them (default); "
                        "fill: fill missing estimates KITTI-devkit style (background interpolation) first and "
                        "score every gt pixel")
    p.add_argument("--out", type=Path, default=None,
                   help="results folder (default DATA/eval/depth/<split>-<gt>[-fill])")
    p.add_argument("--figures", type=int, default=4, help="figures for the first N frames (default 4; 0 = none)")
    p.add_argument("--overwrite", action="store_true", help="replace existing results in --out")


def resolve_source_name(layout: DatasetLayout, text: str) -> str:
    """A folder name under DATA/depth/ as given, or the folder of a source spec (``sgbm?mode=hh``)."""
    if (layout.root / "depth" / text).is_dir():
        return text
    try:
        name = build_source(text).name
    except DepthsegError:
        return text  # evaluate_depth reports the missing folder, listing those that exist
    return name if (layout.root / "depth" / name).is_dir() else text


def run(args: argparse.Namespace) -> int:
    from depthseg.depth.figures import depth_figure  # matplotlib only when this command runs

    layout = DatasetLayout(args.data)
    suffix = "-fill" if args.holes == "fill" else ""
    out = args.out or layout.root / "eval" / "depth" / f"{args.split}-{args.gt}{suffix}"
    metrics_path = out / "metrics.json"
    sources = list(dict.fromkeys(resolve_source_name(layout, s) for s in args.source))
    check_sources(layout, sources)  # a wrong source name is the first thing to hear about
    if metrics_path.exists() and not args.overwrite:
        raise DepthsegError(f"{metrics_path}: results exist (use --overwrite or another --out)")
    ids = dataset_frames(layout, args.split)
    result = evaluate_depth(layout, sources, ids, gt=args.gt, holes=args.holes)
    result["split"] = args.split
    table = format_table(result)
    print(table)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(metrics_path, to_json(result))
    atomic_write_text(out / "table.txt", table + "\n")
    for fid in result["frames"][: max(0, args.figures)]:
        gt = read_depth_png(gt_path(layout, args.gt, fid))
        preds = {s: read_depth_png(layout.depth(s, fid)) for s in sources}
        if args.holes == "fill":  # show the maps as they were scored
            focal, baseline = frame_calib(layout, fid)
            preds = {s: fill_holes(p, focal, baseline) for s, p in preds.items()}
        depth_figure(out / "figures" / f"{fid}.png", f"{fid} ({args.gt})", read_rgb(layout.image_2(fid)), gt, preds)
    from depthseg.depth.confidence import report_confidence  # SCADC's confidence maps, when a source has them

    report_confidence(layout, sources, result["frames"], out)
    print(f"wrote {metrics_path} and {min(len(result['frames']), max(0, args.figures))} figures in {out / 'figures'}")
    return 0
