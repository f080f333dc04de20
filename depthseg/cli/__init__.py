"""The ``depthseg`` command line: one subcommand a module of this package.

Each module defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``; a command that reads a
config file also defines ``resolve_config(args)`` (the config it runs with, see :func:`resolved_config`). User
errors (:class:`depthseg.errors.DepthsegError`) are printed as one line on stderr with exit status 2.
:mod:`depthseg.cli.runners` runs the stages of ``demo`` and ``run``.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Sequence
from typing import Any

from depthseg.cli import (
    add_gt,
    compare,
    demo,
    depth,
    evaluate_depth,
    evaluate_seg,
    export,
    import_cityscapes,
    import_dc,
    match_raw,
    predict,
    run,
    synth,
    train_depth,
    train_seg,
    train_toy,
)
from depthseg.engine.config import config_to_dict
from depthseg.errors import DepthsegError

COMMANDS = {
    "synth": synth,
    "match-raw": match_raw,
    "add-gt": add_gt,
    "import-dc": import_dc,
    "depth": depth,
    "evaluate-depth": evaluate_depth,
    "train-toy": train_toy,
    "train-depth": train_depth,
    "train-seg": train_seg,
    "import-cityscapes": import_cityscapes,
    "evaluate-seg": evaluate_seg,
    "predict": predict,
    "compare": compare,
    "demo": demo,
    "run": run,
    "export": export,
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="depthseg", description="Scene-completeness-aware RGB-D semantic segmentation (SCADC + SSMA).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in COMMANDS.items():
        p = sub.add_parser(name, help=module.HELP, description=module.__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_arguments(p)
    return parser


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The parsed command line (``args.command`` names the subcommand); exits 2 with argparse's message on a bad
    one."""
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:
        # argparse takes positional KEY=VALUE overrides only before the first option; accept them anywhere
        if hasattr(args, "overrides") and all("=" in e and not e.startswith("-") for e in extra):
            args.overrides = [*args.overrides, *extra]
        else:
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
    return args


def resolved_config(argv: Sequence[str]) -> dict[str, Any] | None:
    """The config a command line runs with, as plain data: its ``--config`` file with the file's ``base:`` merged
    in and the overrides applied, checked as the command checks it; None for a command without a config.

    Raises:
        DepthsegError: the config does not load (the message names the file or the key).
    """
    args = parse_args(argv)
    resolve = getattr(COMMANDS[args.command], "resolve_config", None)
    return None if resolve is None else config_to_dict(resolve(args))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``depthseg`` and ``python -m depthseg``; returns the exit status."""
    args = parse_args(argv)
    previous = _raise_on_sigterm()
    try:
        return COMMANDS[args.command].run(args)
    except DepthsegError as e:
        if os.environ.get("RANK", "0") == "0":  # under torchrun every rank fails alike: say it once
            print(f"depthseg {args.command}: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into `head` and the like: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except KeyboardInterrupt:
        print(f"depthseg {args.command}: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print(f"depthseg {args.command}: terminated (SIGTERM)", file=sys.stderr)
        return 128 + signal.SIGTERM
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


class Terminated(BaseException):
    """SIGTERM (a scheduler, ``timeout``, ``kill``): unwinds like Ctrl-C, so staged outputs are cleaned up."""


def _on_sigterm(signum, frame):  # noqa: ARG001
    raise Terminated()


def _raise_on_sigterm():
    """Turn SIGTERM into :class:`Terminated` while a command runs (the training engine installs its own handler,
    which checkpoints first). Returns the previous handler, or None off the main thread."""
    try:
        return signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread
        return None
