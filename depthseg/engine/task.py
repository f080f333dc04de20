"""What a task (SCADC depth completion, an SSMA stage, the toy regression) gives the engine.

The engine owns the loop: process group, device, sampler and loader, optimiser, schedule, AMP, clipping,
validation, checkpoints, logging and signals. A task owns the science: the model, the data, the loss and the
validation metrics. A task is a plain object; :func:`check_task` runs when training starts and refuses a public
method that is not a hook (a misspelt optional hook would otherwise be skipped without a word).
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable, Iterable, Mapping
from typing import Any, Protocol, runtime_checkable

import torch
from torch import nn
from torch.utils.data import Dataset

from depthseg.errors import DepthsegError

#: the key of a loss dict that holds the total to minimise.
TOTAL = "total"

REQUIRED_HOOKS = ("build_model", "train_dataset", "training_step")
#: the validation hooks come together: all three or none.
VALIDATION_HOOKS = ("val_dataset", "val_metrics", "validation_step")
OPTIONAL_HOOKS = ("collate_fn", "param_groups", "on_train_mode", "init_sources", *VALIDATION_HOOKS)
HOOKS = REQUIRED_HOOKS + OPTIONAL_HOOKS


@runtime_checkable
class Task(Protocol):
    """The interface a task implements (structurally; no base class needed).

    Required:
        build_model(): the plain ``nn.Module`` (the engine moves it to the device and wraps it).
        train_dataset(): a map-style dataset of samples (the engine's sampler picks the order).
        training_step(model, batch): forward and loss on a batch already on the device; returns a dict of
            named scalar tensors including ``"total"`` (the value minimised); the other terms are logged as
            ``train/<name>``. ``model`` may be the DDP wrapper: call it, do not reach into it.

    Optional:
        collate_fn(samples): the loaders' collate function (training and validation).
        param_groups(model) -> list of dicts: optimiser groups with ``params`` and optional ``lr_scale`` (rate
            ``train.lr * lr_scale``), ``name`` (logged as ``lr/<name>``; unnamed groups as ``lr/group<i>``) and
            any optimiser option (e.g. ``weight_decay: 0.0``).
        on_train_mode(model): called after ``model.train()``, e.g. to keep frozen experts' BatchNorm in eval.
        init_sources() -> list of :class:`depthseg.engine.checkpoint.InitSource`: weights copied from other
            checkpoints into the new model on a fresh start (never on a resume).
        val_dataset() -> Dataset or None; val_metrics() -> dict of fresh ``torchmetrics.Metric`` objects;
            validation_step(model, batch, metrics): updates the metrics from one batch (already on the device;
            the unwrapped model in eval mode; under ``torch.no_grad()``). The engine runs them every
            ``train.val_every`` steps and at the end; see :mod:`depthseg.engine.validation`.

    Every other public method is an error at start: name helper methods with a leading underscore.
    """

    def build_model(self) -> nn.Module: ...

    def train_dataset(self) -> Dataset: ...

    def training_step(self, model: nn.Module, batch: Any) -> Mapping[str, torch.Tensor]: ...


def _is_method(obj: Any) -> bool:
    return inspect.isfunction(obj) or inspect.ismethod(obj) or isinstance(obj, (staticmethod, classmethod,
                                                                                functools.partial))


def check_task(task: object) -> None:
    """Refuse a task whose hooks the engine would misread.

    Raises:
        DepthsegError: a required hook is missing; a public method (of the class or set on the instance) is no
            hook, e.g. a misspelt ``val_dataset``; or only some of the validation hooks are defined.
    """
    name = type(task).__name__
    missing = [h for h in REQUIRED_HOOKS if not callable(getattr(task, h, None))]
    if missing:
        raise DepthsegError(f"task {name}: missing required hook {missing[0]} "
                            f"(required: {', '.join(REQUIRED_HOOKS)})")
    cls = type(task)
    public = {n for n in dir(cls) if not n.startswith("_") and _is_method(inspect.getattr_static(cls, n))}
    public |= {n for n, v in getattr(task, "__dict__", {}).items() if not n.startswith("_") and _is_method(v)}
    unknown = sorted(public - set(HOOKS))
    if unknown:
        raise DepthsegError(f"task {name}: {unknown[0]!r} is not a task hook (name helper methods with a leading "
                            f"underscore; valid hooks: {', '.join(HOOKS)})")
    present = [h for h in VALIDATION_HOOKS if callable(getattr(task, h, None))]
    if present and len(present) < len(VALIDATION_HOOKS):
        absent = [h for h in VALIDATION_HOOKS if h not in present]
        raise DepthsegError(f"task {name}: validation needs {', '.join(VALIDATION_HOOKS)}; {', '.join(absent)} "
                            f"missing")


def optional_hook(task: object, name: str) -> Callable[..., Any] | None:
    """The task's optional hook ``name`` or None."""
    if name not in OPTIONAL_HOOKS:
        raise ValueError(f"{name!r} is not an optional hook")  # a programming error in the engine
    hook = getattr(task, name, None)
    return hook if callable(hook) else None


def param_groups(task: object, model: nn.Module) -> Iterable[Any]:
    """The task's parameter groups, or all trainable parameters of ``model``."""
    hook = optional_hook(task, "param_groups")
    return hook(model) if hook else [p for p in model.parameters() if p.requires_grad]
