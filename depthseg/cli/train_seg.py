"""Train a segmenter with the training engine: AdapNet++ on RGB or on encoded depth (stage 1), SSMA from two
experts (stage 2). The config's ``model.arch`` picks the stage; every config key is listed in its YAML file.

Validation mIoU (``val/miou``) is logged every ``train.val_every`` steps and, with ``train.monitor=val/miou``,
the best weights are kept as ``checkpoints/best.pt``. Exit status: 0 when finished, 130/143 after a clean
checkpoint on SIGINT/SIGTERM (continue with --resume auto), 2 on a user error or a non-finite loss.

examples:
  depthseg train-seg --config configs/adapnet_rgb_synth.yaml data.root=runs/demo/rgbd
  depthseg train-seg --config configs/adapnet_depth_kitti.yaml data.depth_source=sgbm depth.name=jet
  depthseg train-seg --config configs/ssma_kitti.yaml fusion.rgb_checkpoint=runs/rgb/checkpoints/best.pt \\
      fusion.depth_checkpoint=runs/depth/checkpoints/best.pt fusion.experts=finetune
  torchrun --standalone --nproc_per_node 4 -m depthseg train-seg --config configs/ssma_kitti.yaml
"""

from __future__ import annotations

import argparse

from depthseg.engine.command import add_training_arguments, run_training
from depthseg.engine.config import load_config

HELP = "train AdapNet++ (RGB or depth) or SSMA (RGB + depth) on a dataset with the training engine"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_training_arguments(p)


def resolve_config(args: argparse.Namespace):
    """The config this command line trains with (its file, the file's base, the overrides)."""
    from depthseg.segmentation.config import SegConfig  # imports torch: not needed to build the parser

    return load_config(SegConfig, args.config, args.overrides)


def run(args: argparse.Namespace) -> int:
    from depthseg.segmentation.config import SegConfig
    from depthseg.segmentation.tasks import SegmentationTask

    return run_training(args, SegConfig, SegmentationTask, config=resolve_config(args))
