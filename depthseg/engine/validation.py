"""The engine-owned validation loop and the best-checkpoint rule.

A task with validation hooks gives a dataset (``val_dataset()``), fresh torchmetrics metrics (``val_metrics()``)
and ``validation_step(model, batch, metrics)``. Every ``train.val_every`` steps and at the end of a run, each
process evaluates its shard of the validation set — rank ``r`` of ``N`` takes samples ``r, r + N, r + 2N, ...``,
so every sample is seen exactly once (PyTorch's DistributedSampler pads the set with repeated samples, which
biases a mean over a 20-frame set) — and ``Metric.compute()`` reduces the metric states over the processes.

Logged names: a metric ``name`` whose ``compute()`` gives a scalar is ``val/<name>``; a dict of scalars gives
``val/<name>/<key>``; a 1-D tensor (e.g. per-class IoU) gives ``val/<name>/<index>``.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset, Sampler
from torchmetrics import Metric

from depthseg.engine.seeding import worker_init_fn
from depthseg.errors import DepthsegError


class ShardSampler(Sampler[int]):
    """Indices ``rank, rank + world, ...`` of a dataset of ``size`` samples: a split without padding or dropping.

    Ranks may get one sample fewer than others; metrics reduced by torchmetrics still count each sample once.
    """

    def __init__(self, size: int, rank: int, world_size: int) -> None:
        if not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} outside a world of {world_size}")
        self.size, self.rank, self.world_size = size, rank, world_size

    def __iter__(self) -> Iterator[int]:
        return iter(range(self.rank, self.size, self.world_size))

    def __len__(self) -> int:
        return len(range(self.rank, self.size, self.world_size))


def val_loader(dataset: Dataset, *, rank: int, world_size: int, batch_size: int, workers: int,
               collate_fn: Callable | None, pin_memory: bool) -> DataLoader:
    """This rank's validation loader: its shard in order, the last batch possibly smaller.

    Its workers are shielded from the job-wide SIGINT/SIGTERM like the training loader's, so that a signal during
    a validation still ends in a checkpoint.
    """
    sampler = ShardSampler(len(dataset), rank, world_size)  # type: ignore[arg-type]
    return DataLoader(dataset, batch_size=batch_size, sampler=sampler, num_workers=workers, collate_fn=collate_fn,
                      pin_memory=pin_memory, drop_last=False, worker_init_fn=worker_init_fn)


def check_metrics(metrics: Any, task_name: str) -> dict[str, Metric]:
    """The task's ``val_metrics()``: a non-empty dict of torchmetrics ``Metric`` objects, names without ``/``.

    Raises:
        DepthsegError: anything else, naming the task and the offending entry.
    """
    if not isinstance(metrics, Mapping) or not metrics:
        raise DepthsegError(f"task {task_name}: val_metrics() must return a non-empty dict of torchmetrics "
                            f"Metric objects, got {type(metrics).__name__}")
    for name, metric in metrics.items():
        if not isinstance(metric, Metric):
            raise DepthsegError(f"task {task_name}: val_metrics()[{name!r}] is a {type(metric).__name__}, not a "
                                f"torchmetrics Metric (DDP reduction is torchmetrics')")
        if not isinstance(name, str) or not name or "/" in name:
            raise DepthsegError(f"task {task_name}: val_metrics() name {name!r}: a non-empty string without '/'")
    return dict(metrics)


def metric_values(name: str, value: Any) -> dict[str, float]:
    """The logged scalars of one metric's ``compute()`` result (see the module docstring for the names).

    Raises:
        DepthsegError: a result that is neither a scalar, a dict of scalars nor a 1-D tensor.
    """
    key = f"val/{name}"
    if isinstance(value, Mapping):
        out: dict[str, float] = {}
        for k, v in value.items():
            out.update(metric_values(f"{name}/{k}", v))
        return out
    if isinstance(value, torch.Tensor) and value.dim() == 1:
        return {f"{key}/{i}": float(v) for i, v in enumerate(value.tolist())}
    if isinstance(value, torch.Tensor) and value.numel() == 1:
        return {key: float(value)}
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return {key: float(value)}
    shape = list(value.shape) if isinstance(value, torch.Tensor) else type(value).__name__
    raise DepthsegError(f"validation metric {name!r}: compute() gave {shape}; expected a scalar, a dict of "
                        f"scalars or a 1-D tensor")


def run_validation(model: nn.Module, loader: DataLoader, metrics: Mapping[str, Any],
                   step_fn: Callable[[nn.Module, Any, Mapping[str, Any]], None],
                   to_device: Callable[[Any], Any], autocast: contextlib.AbstractContextManager | None = None
                   ) -> dict[str, float]:
    """Evaluate ``model`` on this rank's shard and compute the metrics over every rank.

    Args:
        model: the unwrapped model; put in eval mode here (the caller restores training mode).
        loader: this rank's shard (:func:`val_loader`). metrics: name -> torchmetrics Metric on the device.
        step_fn: the task's ``validation_step(model, batch, metrics)``.
        to_device: moves a batch to the device. autocast: the training's autocast context, if any.

    Returns:
        The logged scalars, ``val/<name>`` and ``val/<name>/<key>``.
    """
    for metric in metrics.values():
        metric.reset()
    model.eval()
    with torch.no_grad():
        for batch in loader:
            with autocast if autocast is not None else contextlib.nullcontext():
                step_fn(model, to_device(batch), metrics)
    out: dict[str, float] = {}
    for name, metric in metrics.items():  # compute() all-gathers the states: every rank calls it, in this order
        out.update(metric_values(name, metric.compute()))
    return out


class BestTracker:
    """The best monitored validation value so far and whether a new one beats it.

    Args:
        monitor: the logged name, e.g. ``val/miou`` (empty: off). mode: ``max`` or ``min``.
    """

    def __init__(self, monitor: str, mode: str) -> None:
        self.monitor, self.mode = monitor, mode
        self.value: float | None = None
        self.step: int | None = None

    def update(self, metrics: Mapping[str, float], step: int) -> bool:
        """Record ``metrics`` of ``step``; True when the monitored value is a new best (a NaN never is).

        Raises:
            DepthsegError: the monitored name is not among the validation's values.
        """
        if not self.monitor:
            return False
        if self.monitor not in metrics:
            raise DepthsegError(f"train.monitor={self.monitor}: not a validation value (logged: "
                                f"{', '.join(sorted(metrics)) or 'none'})")
        value = float(metrics[self.monitor])
        if not math.isfinite(value):
            return False
        better = self.value is None or (value > self.value if self.mode == "max" else value < self.value)
        if better:
            self.value, self.step = value, step
        return better

    def state_dict(self) -> dict[str, Any]:
        """Plain data for a step checkpoint."""
        return {"monitor": self.monitor, "mode": self.mode, "value": self.value, "step": self.step}

    def load_state_dict(self, state: Mapping[str, Any] | None) -> None:
        """Continue from a checkpoint's record; a record of another monitor or mode starts afresh."""
        if state and state.get("monitor") == self.monitor and state.get("mode") == self.mode:
            self.value, self.step = state.get("value"), state.get("step")
