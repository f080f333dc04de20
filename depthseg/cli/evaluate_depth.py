"""Score depth sources against a dataset's ground truth: print three tables (all, lower and upper scene each),
write metrics.json and PNG figures (depth and error maps on one colour scale, sources side by side) into --out
(default DATA/eval/depth/<split>-<gt>, with -crop_kitti for --crop kitti). Existing results are kept unless
--overwrite.

Tables: [kitti] the KITTI way (holes filled as the KITTI depth devkit fills them, every gt pixel scored; D1 with
the stereo devkit's fill, pooled over pixels); [over_estimated] errors over the pixels with an estimate only,
with completeness beside them; [scadc] SCADC's released metric (0 < gt <= 50 m, metres). Every source is averaged
over the same frames; each row gives its frame and pixel counts.

example:
  depthseg evaluate-depth --data kitti_rgbd --source sgbm --source ipbasic --split val
  depthseg evaluate-depth --data kitti_rgbd --source sgbm --crop kitti   # val_selection_cropped's 1216x352
  depthseg evaluate-depth --data synth_rgbd --source sgbm --gt dense     # upper-scene completeness
"""

from __future__ import annotations

import argparse
from pathlib import Path

from depthseg.data.layout import SPLITS, DatasetLayout
from depthseg.depth.generate import dataset_frames
from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_json, atomic_write_text
from depthseg.io.depth_png import read_depth_png
from depthseg.io.images import read_rgb

# depthseg.depth.evaluate's GT_FOLDERS and CROPS, spelt out so that building the parser does not import torch
GT_KINDS = ("groundtruth", "dense")
CROPS = ("none", "kitti")

HELP = "score depth maps against ground truth: table, metrics.json, figures"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, required=True, help="dataset folder written by match-raw")
    p.add_argument("--source", action="append", required=True,
                   help="a folder name under DATA/depth/ or the source spec that wrote it (repeat for several)")
    p.add_argument("--gt", choices=GT_KINDS, default="groundtruth",
                   help="groundtruth: KITTI semi-dense lidar ground truth (default); dense: full-frame maps")
    p.add_argument("--split", choices=("all", *SPLITS), default="val", help="frames to score (default val)")
    p.add_argument("--crop", choices=CROPS, default="none",
                   help="kitti: score KITTI Depth Completion's val_selection_cropped region, the bottom-centre "
                        "1216x352 (top = H - 352, left = (W - 1216) // 2), as the SCADC and SSDC papers do; "
                        "none: the whole frame (default)")
    p.add_argument("--out", type=Path, default=None,
                   help="results folder (default DATA/eval/depth/<split>-<gt>[-crop_kitti])")
    p.add_argument("--figures", type=int, default=4, help="figures for the first N frames (default 4; 0 = none)")
    p.add_argument("--overwrite", action="store_true", help="replace existing results in --out")


def resolve_source_name(layout: DatasetLayout, text: str) -> str:
    """A folder name under DATA/depth/ as given, or the folder of a source spec (``sgbm:mode=hh``)."""
    if (layout.root / "depth" / text).is_dir():
        return text
    from depthseg.depth.registry import source_folder  # the sources (and the stereo matcher) only to name a spec

    try:
        name = source_folder(text)
    except DepthsegError:
        return text  # evaluate_depth reports the missing folder, listing those that exist
    return name if (layout.root / "depth" / name).is_dir() else text


def run(args: argparse.Namespace) -> int:
    from depthseg.depth.devkit import kitti_crop  # torch (and matplotlib) only when this command runs
    from depthseg.depth.evaluate import check_sources, evaluate_depth, format_table, gt_path, to_json
    from depthseg.depth.figures import depth_figure

    layout = DatasetLayout(args.data)
    suffix = "-crop_kitti" if args.crop == "kitti" else ""
    out = args.out or layout.root / "eval" / "depth" / f"{args.split}-{args.gt}{suffix}"
    metrics_path = out / "metrics.json"
    sources = list(dict.fromkeys(resolve_source_name(layout, s) for s in args.source))
    check_sources(layout, sources)  # a wrong source name is the first thing to hear about
    if metrics_path.exists() and not args.overwrite:
        raise DepthsegError(f"{metrics_path}: results exist (use --overwrite or another --out)")
    ids = dataset_frames(layout, args.split)
    result = evaluate_depth(layout, sources, ids, gt=args.gt, crop=args.crop)
    result["split"] = args.split
    table = format_table(result)
    print(table)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(metrics_path, to_json(result))
    atomic_write_text(out / "table.txt", table + "\n")
    for fid in result["frames"][: max(0, args.figures)]:
        gt, rgb = read_depth_png(gt_path(layout, args.gt, fid)), read_rgb(layout.image_2(fid))
        preds = {s: read_depth_png(layout.depth(s, fid)) for s in sources}  # the maps as the sources wrote them
        if args.crop == "kitti":
            gt, rgb = kitti_crop(gt), kitti_crop(rgb.transpose(2, 0, 1)).transpose(1, 2, 0)
            preds = {s: kitti_crop(p) if p.shape != gt.shape else p for s, p in preds.items()}
        depth_figure(out / "figures" / f"{fid}.png", f"{fid} ({args.gt})", rgb, gt, preds)
    from depthseg.depth.confidence import report_confidence  # SCADC's confidence maps, when a source has them

    report_confidence(layout, sources, result["frames"], out)
    print(f"wrote {metrics_path} and {min(len(result['frames']), max(0, args.figures))} figures in {out / 'figures'}")
    return 0
