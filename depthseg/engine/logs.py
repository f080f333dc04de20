"""Run outputs on rank 0: scalars to CSV (and TensorBoard when installed), run.json, resolved config.

``scalars.csv`` is in long format, one row a value: ``step,name,value`` (e.g. ``120,train/total,0.031``), so that
validation metrics and new loss terms need no header change. When a run resumes at step ``s``, rows after ``s``
(logged after the checkpoint by the interrupted process) are dropped first, so every step appears once.
"""

from __future__ import annotations

import csv
import datetime
import io
import json
import math
import os
import platform
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, TypedDict

import torch

from depthseg.io.atomic import atomic_write_json, atomic_write_text

SCALARS_NAME = "scalars.csv"
RUN_JSON = "run.json"
CONFIG_NAME = "config.yaml"


class BestRecord(TypedDict):
    """``run.json``'s ``best``: the monitored value of ``checkpoints/best.pt`` and the step it was reached at."""

    monitor: str
    value: float
    step: int
    checkpoint: str | None


class RunRecord(TypedDict, total=False):
    """``run.json``: what a training run is doing or did, rewritten by rank 0 at the start, at each checkpoint, at a
    new best and at the end.

    The trainer's keys: ``status`` (``running``, then ``completed``, ``interrupted``, ``paused`` or ``failed``),
    ``step``, ``total_steps``, ``steps_per_epoch``, ``world_size``, ``device``, ``resumed_from`` (checkpoint path or
    None), ``init_sources`` (weights copied in at the start: path, sha256, tensors), ``checkpoint`` (the newest),
    ``best`` (:class:`BestRecord` or None), at the end ``metrics`` (the last validation's values), on a failure
    ``error``. :func:`write_run_json` adds the environment: ``written_at``, ``argv``, ``host``, ``pid``,
    ``python``, ``torch``, ``cuda``.
    """

    status: Literal["running", "completed", "interrupted", "paused", "failed"]
    step: int
    total_steps: int
    steps_per_epoch: int
    world_size: int
    device: str
    resumed_from: str | None
    init_sources: list[dict[str, Any]]
    checkpoint: str | None
    best: BestRecord | None
    metrics: dict[str, float]
    error: str
    written_at: str
    argv: list[str]
    host: str
    pid: int
    python: str
    torch: str
    cuda: str | None


class ScalarLog:
    """Appends scalars to ``<run>/scalars.csv`` and, when importable and wanted, TensorBoard events.

    Args:
        run_dir: the run folder. resume_step: drop rows after this step first (None: start a new file).
        tensorboard: try to write TensorBoard events to ``<run>/tensorboard``. log: where notices go.
    """

    def __init__(self, run_dir: str | Path, *, resume_step: int | None, tensorboard: bool, log=print) -> None:
        self.path = Path(run_dir) / SCALARS_NAME
        if resume_step is None or not self.path.is_file():
            atomic_write_text(self.path, "step,name,value\n")
        else:
            rows = list(csv.reader(io.StringIO(self.path.read_text(encoding="utf-8"))))
            keep = [rows[0]] + [r for r in rows[1:] if len(r) == 3 and r[0].isdigit() and int(r[0]) <= resume_step]
            buf = io.StringIO()
            csv.writer(buf, lineterminator="\n").writerows(keep)
            atomic_write_text(self.path, buf.getvalue())
        self._file = open(self.path, "a", encoding="utf-8", newline="")  # noqa: SIM115 (closed in close())
        self._csv = csv.writer(self._file, lineterminator="\n")
        self._tb = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:
                log("tensorboard: not installed; scalars go to scalars.csv only (pip install tensorboard)")
            else:
                self._tb = SummaryWriter(str(Path(run_dir) / "tensorboard"), purge_step=resume_step)

    def write(self, step: int, scalars: Mapping[str, float]) -> None:
        """Append one row per scalar and flush (a crash loses at most the row being written)."""
        for name, value in scalars.items():
            self._csv.writerow([step, name, repr(float(value))])
            if self._tb is not None and math.isfinite(value):
                self._tb.add_scalar(name, value, step)
        self._file.flush()

    def close(self) -> None:
        """Close the CSV file and the TensorBoard writer."""
        self._file.close()
        if self._tb is not None:
            self._tb.close()


def read_scalars(path: str | Path) -> list[tuple[int, str, float]]:
    """The rows of a ``scalars.csv`` as ``(step, name, value)``."""
    with open(path, encoding="utf-8", newline="") as f:
        rows = list(csv.reader(f))[1:]
    return [(int(s), n, float(v)) for s, n, v in rows]


def write_run_json(run_dir: str | Path, info: RunRecord) -> Path:
    """Write ``run.json`` (:class:`RunRecord`): ``info`` plus the environment (versions, host, command line, time)."""
    env = {
        "written_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "argv": sys.argv,
        "host": platform.node(),
        "pid": os.getpid(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "cuda": torch.version.cuda,
    }
    return atomic_write_json(Path(run_dir) / RUN_JSON, {**info, **env})


def read_run_json(run_dir: str | Path) -> RunRecord:
    """The run's ``run.json`` (:class:`RunRecord`)."""
    return json.loads((Path(run_dir) / RUN_JSON).read_text(encoding="utf-8"))
