"""How ``depthseg demo`` and ``depthseg run`` run their stages: the runner the CLI passes into the pipeline
(:class:`depthseg.pipeline.stages.Pipeline`, which never imports the CLI).

A training stage runs in its own process (``python -m depthseg ...``, or ``torchrun`` with several processes a
node), every other stage in this process through :func:`depthseg.cli.main`, the entry point a user types. A
training changes process-wide state that would otherwise leak into the stages after it:
``torch.use_deterministic_algorithms`` (``train.deterministic``), torch's thread count, the random generators'
states, CUDA's memory and cuBLAS workspace, signal handlers. A child process costs its start and its imports
(torch, torchmetrics) once a training: 21.6 s, measured once on 2 cores under a load average of about 6 (the same
2-step toy training took 0.13 s in-process after a warm-up), against the minutes of a demo's training stage.

While a child runs, SIGINT, SIGTERM and SIGHUP that reach this process are passed on to it, exactly once each (it
runs in its own session, so a Ctrl-C of the terminal does not reach it twice): a training then checkpoints and
exits 130 or 143, which the pipeline reports as an interrupted stage that a rerun continues.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from depthseg.pipeline.stages import Runner, Stage

#: the signals passed on to a stage's child process
FORWARDED = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


def run_in_process(stage: Stage, argv: list[str]) -> int:  # noqa: ARG001 (the runner's signature)
    """Run the command through :func:`depthseg.cli.main` in this process."""
    from depthseg.cli import main

    try:
        return main(argv)
    except SystemExit as e:  # argparse rejected the command line (it printed why)
        return e.code if isinstance(e.code, int) else 2


def depthseg_command(argv: Sequence[str]) -> list[str]:
    """``python -m depthseg ARGV`` with this interpreter."""
    return [sys.executable, "-m", "depthseg", *argv]


def torchrun_command(argv: Sequence[str], nproc_per_node: int) -> list[str]:
    """``python -m torch.distributed.run --standalone --nproc_per_node=N -m depthseg ARGV``."""
    return [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc_per_node}",
            "-m", "depthseg", *argv]


def _child_env() -> dict[str, str]:
    """This environment, with the folder this process imported ``depthseg`` from first on ``PYTHONPATH``: the child
    runs the code whose fingerprint keyed the stage."""
    import depthseg

    root = str(Path(depthseg.__file__).resolve().parents[1])
    path = os.environ.get("PYTHONPATH", "")
    return {**os.environ, "PYTHONPATH": root + (os.pathsep + path if path else "")}


def run_child(command: Sequence[str]) -> int:
    """Run ``command`` to its end, passing on the signals of :data:`FORWARDED`; returns its exit status (128 + N
    for a child ended by signal N)."""
    proc = subprocess.Popen(list(command), env=_child_env(), start_new_session=True)
    main_thread = threading.current_thread() is threading.main_thread()
    previous = {}
    if main_thread:
        def forward(signum, frame):  # noqa: ARG001
            if proc.poll() is None:
                proc.send_signal(signum)

        previous = {s: signal.signal(s, forward) for s in FORWARDED}
    try:
        status = proc.wait()
    except BaseException:  # not a signal (those are forwarded): stop the child before this process unwinds
        proc.terminate()
        proc.wait()
        raise
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 128 - status if status < 0 else status


def stage_runner(nproc_per_node: int = 1) -> Runner:
    """The pipeline's runner: training stages in a child process (under ``torchrun`` with ``nproc_per_node`` > 1),
    the others in this process."""

    def run(stage: Stage, argv: list[str]) -> int:
        if not stage.training:
            return run_in_process(stage, argv)
        if nproc_per_node > 1:
            return run_child(torchrun_command(argv, nproc_per_node))
        return run_child(depthseg_command(argv))

    return run
