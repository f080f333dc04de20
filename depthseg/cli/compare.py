"""Compare segmentation evaluations (folders of `depthseg evaluate-seg`): report.md, report.json and PNGs in --out.

The report holds a table of mIoU, pixel accuracy and upper/lower-scene mIoU per model with the difference to the
baseline (the first --eval, the RGB-only row, unless --baseline), per-class IoU (table and bar chart), where depth
helps most (per-class gains, whole image and regions), confusion matrices and a grid of examples (image, ground
truth, predictions, depth, the lidar's top line). Every number is read from the evaluations' metrics.json.

Runs of one model with several seeds: name them MODEL@SEED; they are reported as mean ± standard deviation.

Two mIoUs: the benchmark one (classes in the ground truth or the prediction; a stray prediction of a class absent
from the ground truth scores 0) and the fixed-list one (the classes with ground-truth pixels, the same for every
model). Paired differences of the fixed-list mIoU (whole image, upper, lower scene) come with a percentile-bootstrap
interval over the scored drives (--bootstrap resamples; seed runs are paired by their @SEED tags) and the sentence
the interval supports; --pair A:B picks the pairs (default: every model against the baseline).

example:
  depthseg compare --eval adapnet_rgb=runs/eval/rgb --eval ssma_scadc=runs/eval/ssma_scadc --out runs/report
  depthseg compare --eval rgb@0=e/rgb0 --eval rgb@1=e/rgb1 --eval ssma@0=e/s0 --eval ssma@1=e/s1 --out report
  depthseg compare --eval rgb=e/rgb --eval ssma=e/ssma --eval ssma_sgbm=e/sgbm --pair ssma:rgb \
      --pair ssma:ssma_sgbm --bootstrap 2000 --out report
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
    p.add_argument("--pair", action="append", default=None, metavar="A:B",
                   help="report the paired bootstrap difference A - B; repeat (default: every model against "
                        "--baseline)")
    p.add_argument("--bootstrap", type=int, default=1000, metavar="N",
                   help="bootstrap resamples over drives (default 1000; 0 = no paired differences)")
    p.add_argument("--bootstrap-seed", type=int, default=0, metavar="S", help="seed of the resampling (default 0)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing report folder")


def run(args: argparse.Namespace) -> int:
    from depthseg.errors import DepthsegError
    from depthseg.report.compare import format_summary, parse_pair
    from depthseg.report.write import write_report

    if args.bootstrap < 0:
        raise DepthsegError(f"--bootstrap {args.bootstrap}: must be 0 (none) or more resamples")
    pairs = None if args.pair is None else [parse_pair(p) for p in args.pair]
    report = write_report(args.eval, args.out, baseline=args.baseline, examples=args.examples,
                          overwrite=args.overwrite, pairs=pairs, bootstrap=args.bootstrap,
                          bootstrap_seed=args.bootstrap_seed)
    print(format_summary(report))
    for note in [*report["warnings"], *report["notes"]]:
        print(f"note: {note}")
    print(f"wrote {args.out / 'report.md'}, report.json and {len(report['figures'])} figures")
    return 0
