"""Score a segmenter on a dataset split: mIoU, per-class IoU, pixel accuracy, for the whole image and the upper /
lower scene (above / below each column's top lidar return). Prints the table (percent) and writes --out:

  metrics.json       fractions 0..1: miou, pixel_accuracy, iou {class: value | null}, excluded classes,
                     classes (the fixed list: train ids with ground-truth pixels), miou_fixed, stray classes,
                     regions {upper, lower} (same keys + miou_populated), confusion (19 x 19), per_drive
                     confusions, frames, and the dataset, split, depth source and checkpoint (what `depthseg
                     compare` reads)
  table.txt          the printed table
  pred/<id>.png      with --save-predictions: train ids (uint8)
  pred_color/<id>.png  with --save-predictions: Cityscapes palette

Classes in neither the ground truth nor the prediction have no IoU and are left out of the mean (listed); mIoU
(fixed list) averages over the classes of the ground truth only, so a stray prediction of an absent class adds no 0.
--predictions scores saved train-id PNGs (e.g. another evaluation's pred/) instead of running a checkpoint.
An existing --out is replaced only with --overwrite; the folder appears complete or not at all.

example:
  depthseg evaluate-seg --checkpoint runs/adapnet_rgb/checkpoints/best.pt --data rgbd --out runs/eval/rgb
  depthseg evaluate-seg --checkpoint runs/ssma/checkpoints/best.pt --data rgbd --depth scadc --out runs/eval/ssma \\
      --save-predictions
"""

from __future__ import annotations

import argparse
import functools
from pathlib import Path

from depthseg.data.layout import SPLITS

HELP = "score a segmenter (or saved predictions): metrics.json, table, predictions"


def add_arguments(p: argparse.ArgumentParser) -> None:
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--checkpoint", type=Path, help="training checkpoint of a segmenter")
    what.add_argument("--predictions", type=Path,
                      help="folder of train-id PNGs <id>.png to score instead (or an evaluation folder with pred/)")
    p.add_argument("--data", type=Path, required=True, help="dataset folder (match-raw or import-cityscapes output)")
    p.add_argument("--split", choices=("all", *SPLITS), default="val", help="frames to score (default val)")
    p.add_argument("--depth", default=None, metavar="SOURCE",
                   help="depth source folder under DATA/depth/ for a depth or RGB-D model (default: the one it was "
                        "trained on; with --predictions: the one they used, recorded for the report)")
    p.add_argument("--out", type=Path, required=True, help="results folder")
    p.add_argument("--save-predictions", action="store_true", help="write pred/ and pred_color/ PNGs")
    p.add_argument("--device", default="cpu", help="torch device for --checkpoint (default cpu)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing results folder")


def training_drives(info: dict) -> list[str] | None:
    """The raw drives of the checkpoint's training split, when its dataset is still where the config says."""
    from depthseg.data.layout import DatasetLayout
    from depthseg.errors import DepthsegError
    from depthseg.segmentation.evaluate import frame_drives

    if not info.get("data") or not info.get("train_split"):
        return None
    layout = DatasetLayout(info["data"])
    try:
        return frame_drives(layout, layout.read_split(info["train_split"]))
    except DepthsegError:
        return None


def run(args: argparse.Namespace) -> int:
    from depthseg.data.layout import DatasetLayout
    from depthseg.depth.generate import dataset_frames
    from depthseg.errors import DepthsegError
    from depthseg.segmentation.evaluate import MARKER, evaluate_to_folder, format_table
    from depthseg.segmentation.inference import SavedPredictions, load_predictor, no_depth_reason

    layout = DatasetLayout(args.data)
    if args.depth is not None and not (layout.root / "depth" / args.depth).is_dir():
        raise DepthsegError(f"{layout.root / 'depth' / args.depth}: depth source folder not found (make it with "
                            f"`depthseg depth --data {layout.root} --source {args.depth}`)")
    if args.out.is_dir() and any(args.out.iterdir()) and not args.overwrite:  # say so before loading a model
        raise DepthsegError(f"{args.out}: output folder exists and is not empty; pass --overwrite to replace it")
    ids = dataset_frames(layout, args.split)
    encoding, model, depth = None, None, args.depth
    if args.checkpoint is not None:
        segmenter = load_predictor(args.checkpoint, device=args.device)
        encoding, model = segmenter.encoding_name, dict(segmenter.info)
        if segmenter.needs_depth and depth is None:
            depth = model.get("depth_source")  # the source it was trained on
            if not depth or not (layout.root / "depth" / depth).is_dir():
                raise DepthsegError(f"{args.checkpoint}: the model takes {encoding} depth and {layout.root / 'depth'}"
                                    f" has no {depth or 'trained-on'} folder; pass --depth SOURCE")
        if segmenter.needs_completion_maps and depth is not None:
            raise DepthsegError(f"{args.checkpoint}: the model computes its depth with SCADC from "
                                f"{', '.join(segmenter.completion_maps.values())}; --depth {depth} would not be used")
        if not segmenter.needs_depth and depth is not None:
            raise DepthsegError(f"{args.checkpoint}: {no_depth_reason(segmenter)}; --depth {depth} would not be used")
        model["trained_drives"] = training_drives(model)
        predictor = functools.partial(segmenter, depth_source=depth)
    else:
        predictor = SavedPredictions(args.predictions)
    record = evaluate_to_folder(layout, ids, predictor, args.out, split=args.split, checkpoint=args.checkpoint,
                                depth=depth, encoding=encoding, save_predictions=args.save_predictions,
                                overwrite=args.overwrite, model=model)
    print(format_table(record))
    print(f"wrote {args.out / MARKER} ({len(ids)} frames)" + (", pred/ and pred_color/" if args.save_predictions
                                                             else ""))
    return 0
