"""Train the engine's toy regression task: a smoke test of a machine or cluster set-up in seconds.

It runs the real engine (process group, DistributedDataParallel, sampler, checkpoints, logs, signals) on a
model of a few hundred parameters and synthetic data. Exit status: 0 when finished, 3 when paused by
--stop-after, 130/143 after a clean checkpoint on SIGINT/SIGTERM (continue either with --resume auto), 2 on a
user error or a non-finite loss.

examples:
  depthseg train-toy --config configs/toy.yaml train.output_dir=runs/toy
  torchrun --standalone --nproc_per_node 2 -m depthseg train-toy --config configs/toy.yaml
  torchrun --nnodes 2 --nproc_per_node 8 --rdzv_backend c10d --rdzv_endpoint HOST:29500 --rdzv_id JOB \\
      -m depthseg train-toy --config configs/toy.yaml --resume auto
"""

from __future__ import annotations

import argparse

from depthseg.engine.command import add_training_arguments, run_training
from depthseg.engine.config import load_config

HELP = "train the tiny toy task with the training engine (smoke test for single/multi-GPU set-ups)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_training_arguments(p)


def resolve_config(args: argparse.Namespace):
    """The config this command line trains with (its file, the file's base, the overrides)."""
    from depthseg.engine.toy import ToyConfig  # imports torch: not needed to build the parser

    return load_config(ToyConfig, args.config, args.overrides)


def run(args: argparse.Namespace) -> int:
    from depthseg.engine.toy import ToyConfig, ToyTask

    return run_training(args, ToyConfig, lambda config: ToyTask(config.toy), config=resolve_config(args))
