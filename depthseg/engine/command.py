"""Command-line plumbing shared by the training subcommands (``train-toy``, ``train-depth``, ``train-seg``).

Every training command takes ``--config FILE``, dotted ``KEY=VALUE`` overrides, ``--resume PATH|auto`` and
``--stop-after N``, and runs unchanged under torchrun. This module does not import PyTorch (the trainer is
imported when :func:`run_training` runs), so building the command-line parser stays fast.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from depthseg.engine.config import load_config

C = TypeVar("C")


def add_training_arguments(p: argparse.ArgumentParser, default_config: str | None = None) -> None:
    """Add the arguments common to every training command to ``p``."""
    p.add_argument("--config", type=Path, required=default_config is None, default=default_config,
                   help="complete YAML config (e.g. configs/toy.yaml)" +
                        (f"; default {default_config}" if default_config else ""))
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                   help="dotted overrides of the config, e.g. train.lr=1e-3 train.output_dir=runs/try2")
    p.add_argument("--resume", default=None, metavar="PATH|auto",
                   help="continue from a checkpoint; 'auto' takes the run's newest one or starts fresh")
    p.add_argument("--stop-after", type=int, default=None, metavar="N",
                   help="checkpoint and exit 3 ('paused', not 0: `train && evaluate` stops) after N steps of this "
                        "invocation (for time-limited jobs; continue with --resume auto)")


def run_training(args: argparse.Namespace, config_cls: type[C], make_task: Callable[[C], Any],
                 config: C | None = None) -> int:
    """Load the config (unless the caller passes the one it loaded), build the task, train; returns the exit
    status.

    0: the run is complete; 3: paused by ``--stop-after`` (checkpoint written); 128 + signal (130, 143): stopped by
    SIGINT/SIGTERM after a checkpoint. (User errors and a non-finite loss are exit 2, from ``depthseg.cli``.)
    """
    from depthseg.engine.trainer import fit  # imports torch: only when a command really trains

    if config is None:
        config = load_config(config_cls, args.config, args.overrides)
    result = fit(make_task(config), config, resume=args.resume, stop_after=args.stop_after)
    return result.exit_code
