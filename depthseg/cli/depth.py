"""Compute a depth source's maps for every frame of a dataset: OUT/depth/<source>/<id>.png
(KITTI depth PNGs, metres * 256, 0 = unknown). Existing maps are kept unless --overwrite.

source spec: NAME[:ITEM,ITEM,...], each ITEM KEY=VALUE (a bare VALUE first gives the source's main option: the
DIR of external, the FOLDER of shuffle, the folders of pick). No character of it is special to bash or zsh: no
quotes needed. A value holding ',' goes in --source-arg KEY=VALUE (repeatable, verbatim).
  sgbm                      OpenCV SGBM on image_2/image_3 (options: mode=3way|hh|sgbm, fill=none|background,
                            colour=0|1, num_disparities, block_size, ...)
  ipbasic                   IP-Basic completion of velodyne_raw (method=fast|multiscale, extrapolate, blur)
  external:DIR              DIR/<id>.png maps from elsewhere (kind=depth|disparity|auto, name=FOLDER)
  scadc:checkpoint=PATH     SCADC fusion of two sources' maps (train-depth checkpoint, or official=PATH for the
                            released weights; stereo=NAME, lidar=NAME, name=FOLDER); also writes
                            depth/<name>-confidence/ (16-bit PNG, M_lidar = value / 65535)
  psmnet:checkpoint=PATH    PSMNet stereo with its released weights (pretrained_model_KITTI2015.tar; maxdisp=192,
                            align_corners=1, name=FOLDER, device=auto|cpu|cuda, batch=N, tf32=0|1)
  ssdc:checkpoint=PATH      SSDC lidar completion with its released weights (model_best.pth.tar, rgbd or gd;
                            name=FOLDER, device=auto|cpu|cuda, batch=N, tf32=0|1)
  shuffle:FOLDER            FOLDER's maps, each frame given another drive's of its split (a control; seed=N)
  pick:A,B,...              each frame's map from the first of the folders A, B, ... that holds one (cross-fitted
                            depth; name=FOLDER, default pick-A-B-...; picked.json records the folder of each frame)

example:
  depthseg depth --data kitti_rgbd --source sgbm --workers 2
  depthseg depth --data kitti_rgbd --source external:psmnet_out,kind=disparity --name psmnet
  depthseg depth --data kitti_rgbd --source psmnet:checkpoint=weights/pretrained_model_KITTI2015.tar,batch=2
  depthseg depth --data kitti_dc --source sgbm --shard $SLURM_ARRAY_TASK_ID/8   # task 1..8 of a job array
  depthseg depth --data D --split fold_0/val --source scadc:checkpoint=F0/checkpoints/last.pt,name=scadc-fold0
  depthseg depth --data D --source pick:scadc-fold0,scadc-fold1,scadc --name scadc-xfit
  depthseg depth --data D --source external --source-arg dir=/maps/psmnet,v2 --name psmnet
"""

from __future__ import annotations

import argparse
from pathlib import Path

from depthseg.data.layout import DatasetLayout, check_split_name
from depthseg.data.splits import parse_shard, shard_frames
from depthseg.depth.generate import dataset_frames, write_depth_maps
from depthseg.depth.registry import build_source
from depthseg.depth.source import check_folder_name
from depthseg.parallel import check_workers

HELP = ("compute depth maps of a source (sgbm, ipbasic, external:DIR, scadc, psmnet, ssdc, shuffle:FOLDER, pick:A,B) "
        "for a dataset")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, required=True, help="dataset folder written by match-raw")
    p.add_argument("--source", required=True, metavar="SPEC",
                   help="source spec NAME[:KEY=VALUE,...], e.g. sgbm, sgbm:mode=hh, external:DIR,kind=disparity, "
                        "scadc:checkpoint=PATH (no quotes needed)")
    p.add_argument("--source-arg", action="append", default=[], metavar="KEY=VALUE",
                   help="one more option of the source, taken verbatim (repeatable): for a value holding ',', "
                        "e.g. --source-arg dir=/maps/a,b")
    p.add_argument("--name", default=None,
                   help="output folder under DATA/depth/, letters, digits, '.', '_', '-': the option name=FOLDER of "
                        "the sources that take one (external, scadc, pick, psmnet, ssdc; default external-<dirname>, "
                        "scadc, pick-A-B-..., psmnet, ssdc)")
    p.add_argument("--split", default="all",
                   help="frames to process: all (default), train, val, test, or a fold's fold_<k>/train or "
                        "fold_<k>/val (match-raw --folds)")
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes (default 1)")
    p.add_argument("--shard", default=None, metavar="K/N",
                   help="process shard K of N (1 <= K <= N) of the frames, e.g. one task of a job array: every N-th "
                        "of the sorted ids from the K-th; N shards together write what one run writes")
    p.add_argument("--overwrite", action="store_true", help="recompute maps that exist")


def run(args: argparse.Namespace) -> int:
    check_workers(args.workers)
    if args.split != "all":
        check_split_name(args.split)
    extra = list(args.source_arg)
    if args.name is not None:
        extra.append(f"name={check_folder_name(args.name)}")
    source = build_source(args.source, extra)
    layout = DatasetLayout(args.data)
    ids = dataset_frames(layout, args.split)
    shard = ""
    if args.shard is not None:
        k, n = parse_shard(args.shard)
        total = len(ids)
        ids = shard_frames(ids, k, n)
        shard = f" (shard {k}/{n}: {len(ids)} of {total} frames)"
    summary = write_depth_maps(layout, source, ids, workers=args.workers, overwrite=args.overwrite,
                               sharded=args.shard is not None)
    print(f"depth {source.name}{shard}: {summary.written} written, {summary.skipped} kept (exist) in {summary.folder}")
    return 0
