"""Train SCADC depth completion (stereo + lidar completion + sparse lidar -> depth) with the training engine.

The inputs are depth maps already in the dataset (``depthseg depth --source sgbm`` and ``--source ipbasic``, or
imported ones), named by ``data.stereo`` and ``data.lidar``. Training frames of drives listed in the dataset's
``splits/val_drives.txt`` (its held-out val and test drives) are left out. Exit status: 0 when finished, 130/143
after a clean checkpoint on SIGINT/SIGTERM (continue with --resume auto), 2 on a user error or a non-finite loss.
With post.recalibrate_bn a completed run also writes checkpoints/recalibrated.pt (BatchNorm statistics re-estimated
with the final weights).

examples:
  depthseg train-depth --config configs/scadc_synth.yaml data.root=runs/demo/rgbd train.output_dir=runs/scadc
  depthseg train-depth --config configs/scadc_kitti.yaml --resume auto
  torchrun --standalone --nproc_per_node 4 -m depthseg train-depth --config configs/scadc_kitti.yaml
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from depthseg.engine.command import add_training_arguments, run_training
from depthseg.engine.config import load_config

HELP = "train SCADC depth completion (configs/scadc_kitti.yaml, configs/scadc_synth.yaml)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_training_arguments(p)


def resolve_config(args: argparse.Namespace):
    """The config this command line trains with (its file, the file's base, the overrides)."""
    from depthseg.completion.task import ScadcTrainConfig  # imports torch

    return load_config(ScadcTrainConfig, args.config, args.overrides)


def run(args: argparse.Namespace) -> int:
    from depthseg.completion.task import ScadcTask, ScadcTrainConfig

    config = resolve_config(args)  # once: the file may change during the run
    status = run_training(args, ScadcTrainConfig, ScadcTask, config=config)
    if status == 0 and config.post.recalibrate_bn and os.environ.get("RANK", "0") == "0":
        from depthseg.completion.recalibrate import recalibrate_checkpoint

        out = recalibrate_checkpoint(Path(config.train.output_dir) / "checkpoints" / "last.pt")
        print(f"train-depth: BatchNorm statistics re-estimated over the training frames: {out}")
    return status
