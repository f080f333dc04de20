"""Segment new images with a trained segmenter. Writes into --out:

  pred/<name>.png        train ids (uint8, 0..18)
  pred_color/<name>.png  Cityscapes palette
  predict.json           checkpoint, inputs, frames

With --kitti-submission: <name>.png holding Cityscapes *label ids* (uint8), named as KITTI Semantics' test images
(%06d_10.png), ready to zip and upload (`cd OUT && zip ../submission.zip *_10.png`), plus predict.json.

An RGB-D model needs --depth: a folder of depth PNGs (KITTI encoding, metres * 256) named as the images, encoded
for the network as in training (hole filling, then the checkpoint's encoding; HHA also needs --calib).
An existing --out is replaced only with --overwrite.

example:
  depthseg predict --checkpoint runs/adapnet_rgb/checkpoints/best.pt --images testing/image_2 --out pred_rgb
  depthseg predict --checkpoint runs/ssma/checkpoints/best.pt --images testing/image_2 --depth testing/scadc \\
      --out submission --kitti-submission
"""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "segment new images with a checkpoint (optionally as a KITTI submission)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", type=Path, required=True, help="training checkpoint of a segmenter")
    p.add_argument("--images", type=Path, required=True, help="folder of colour images (*.png, *.jpg)")
    p.add_argument("--depth", type=Path, default=None, help="folder of depth PNGs named as the images (RGB-D model)")
    p.add_argument("--calib", type=Path, default=None,
                   help="K for an HHA depth input: a folder of <name>.json (as match-raw writes) or one JSON file")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--kitti-submission", action="store_true",
                   help="write Cityscapes label ids as <name>.png, named as KITTI's test images")
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output folder")


def run(args: argparse.Namespace) -> int:
    from depthseg.segmentation.inference import load_predictor
    from depthseg.segmentation.predict import find_images, predict_images

    images = find_images(args.images, kitti_names=args.kitti_submission)
    segmenter = load_predictor(args.checkpoint, device=args.device)
    n = predict_images(segmenter, images, args.out, depth_dir=args.depth, calib=args.calib,
                       kitti_submission=args.kitti_submission, overwrite=args.overwrite, checkpoint=args.checkpoint)
    what = "KITTI submission PNGs (label ids)" if args.kitti_submission else "predictions in pred/ and pred_color/"
    print(f"wrote {n} {what} to {args.out}")
    return 0
