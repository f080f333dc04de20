"""Compare segmentation evaluations (folders of `depthseg evaluate-seg`): report.md, report.json and PNGs in --out.

The report holds a table of mIoU, pixel accuracy and upper/lower-scene mIoU per model with the difference to the
baseline (the first --eval, the RGB-only row, unless --baseline), per-class IoU (table and bar chart), where depth
helps most (per-class gains, whole image and regions), confusion matrices and a grid of examples (image, ground
truth, predictions, depth, the lidar's top line). Every number is read from the evaluations' metrics.json.

Runs of one model with several seeds: name them MODEL@SEED; they are reported as mean ± standard deviation.

example:
  depthseg compare --eval adapnet_rgb=runs/eval/rgb --eval ssma_scadc=runs/eval/ssma_scadc --out runs/report
  depthseg compare --eval rgb@0=e/rgb0 --eval rgb@1=e/rgb1 --eval ssma@0=e/s0 --eval ssma@1=e/s1 --out report
"""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "compare segmentation evaluations: report.md, report.json, figures"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--eval", action="append", required=True, metavar="NAME=DIR",
                   help="an evaluate-seg folder and the model's name (NAME@SEED for seed runs); repeat")
    p.add_argument("--out", type=Path, required=True, help="report folder")
    p.add_argument("--baseline", default=None, help="model the differences are taken to (default: the first)")
    p.add_argument("--examples", type=int, default=4, help="frames in the example grid (default 4; 0 = none)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing report folder")


def run(args: argparse.Namespace) -> int:
    from depthseg.report.compare import format_summary
    from depthseg.report.write import write_report

    report = write_report(args.eval, args.out, baseline=args.baseline, examples=args.examples,
                          overwrite=args.overwrite)
    print(format_summary(report))
    for note in [*report["warnings"], *report["notes"]]:
        print(f"note: {note}")
    print(f"wrote {args.out / 'report.md'}, report.json and {len(report['figures'])} figures")
    return 0
