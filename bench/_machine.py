"""What every benchmark prints first, and its refusal to report timings from a loaded machine.

    import _machine                       # bench/ is the script's folder, so it is on sys.path
    ...
    _machine.add_arguments(parser)        # --allow-loaded
    args = parser.parse_args()
    _machine.start(args, "bench_x")       # the machine line; exits REFUSED when the machine is loaded

:func:`start` prints one line: the CPU model, the cores, torch's version and CPU capability
(``torch.backends.cpu.get_cpu_capability()``: the vector instructions its kernels use, e.g. ``AVX2``, ``AVX512``),
torch's threads and the load average. When the 1-minute load average is above the core count, other work is
sharing the cores and timings would be that work's as much as the bench's: the bench says so in one line and
exits with :data:`REFUSED`. ``--allow-loaded`` lets it run anyway; then every line it prints afterwards carries
a warning mark, so that no figure from a loaded machine can be copied without it. The load is read once, before
the bench's own work (which adds its own threads to the average). Benches whose figures are not timings
(accuracies, a finished run's records) pass ``timed=False``: header only.
"""

from __future__ import annotations

import argparse
import io
import os
import platform
import sys

#: exit status of a bench that refused to report (the machine is loaded and --allow-loaded was not given)
REFUSED = 3


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), or what :mod:`platform` knows."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def cores() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def torch_facts() -> str:
    """``torch X, CPU capability Y, N threads`` (or that torch is not importable)."""
    try:
        import torch
    except ImportError:
        return "torch not importable"
    return (f"torch {torch.__version__}, CPU capability {torch.backends.cpu.get_cpu_capability()}, "
            f"{torch.get_num_threads()} torch threads")


def loaded(load: float | None = None) -> bool:
    """True when the 1-minute load average is above the core count."""
    return (os.getloadavg()[0] if load is None else load) > cores()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--allow-loaded", action="store_true",
                        help="report figures although the 1-min load average is above the core count (every line "
                             "printed then carries a warning)")


class _MarkedLines(io.TextIOBase):
    """A text stream that appends ``mark`` to every non-empty line written through it."""

    def __init__(self, stream, mark: str) -> None:
        self._stream, self._mark, self._pending = stream, mark, ""

    def write(self, s: str) -> int:
        text = self._pending + s
        *lines, self._pending = text.split("\n")
        for line in lines:
            self._stream.write(f"{line}{self._mark if line.strip() else ''}\n")
        return len(s)

    def flush(self) -> None:
        self._stream.flush()

    def close_pending(self) -> None:
        if self._pending:
            self._stream.write(self._pending + self._mark)
            self._pending = ""


def start(args: argparse.Namespace, name: str, *, timed: bool = True, note: str = "") -> None:
    """Print the machine line; refuse (exit :data:`REFUSED`) or mark the output when the machine is loaded.

    Call it after the bench has set its thread counts (the line reports torch's) and before its timed work.

    Args:
        args: the parsed arguments (``allow_loaded`` from :func:`add_arguments`).
        name: the bench's name, the start of the refusal line.
        timed: the bench reports timings (False: accuracies or earlier runs' records; no refusal).
        note: appended to the machine line.
    """
    l1, l5, l15 = os.getloadavg()
    n = cores()
    print(f"machine: {cpu_model()}, {n} cores; {torch_facts()}; load average {l1:.2f} {l5:.2f} {l15:.2f}"
          + (f"; {note}" if note else ""), flush=True)
    if not timed or not loaded(l1):
        return
    if not getattr(args, "allow_loaded", False):
        print(f"{name}: refusing to report figures: the 1-min load average {l1:.2f} is above the {n} cores (other "
              f"work shares them); rerun on an idle machine, or pass --allow-loaded to print marked figures",
              flush=True)
        raise SystemExit(REFUSED)
    mark = f"  [LOADED: load {l1:.2f} > {n} cores, not a figure to quote]"
    print(f"{name}: WARNING: load average {l1:.2f} above {n} cores; every line below is marked", flush=True)
    marked = _MarkedLines(sys.stdout, mark)
    sys.stdout = marked  # type: ignore[assignment]
    import atexit

    atexit.register(marked.close_pending)
