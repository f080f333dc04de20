"""The training engine shared by SCADC and SSMA: configs, distributed runs, checkpoints, logs, the loop.

A task (model, data, loss; see :mod:`depthseg.engine.task`) is trained by :func:`depthseg.engine.trainer.fit`
with the ``train`` section (:class:`depthseg.engine.config.TrainConfig`) of its frozen config dataclass.

Importing this package (or its torch-free modules :mod:`~depthseg.engine.config` and
:mod:`~depthseg.engine.command`) does not import PyTorch: the names below that need it are loaded on first use,
so that every ``depthseg`` command starts quickly.
"""

from __future__ import annotations

import importlib
from typing import Any

from depthseg.engine.config import ConfigError, TrainConfig, load_config

#: names re-exported from modules that import torch, loaded on first access.
_LAZY = {
    "TOTAL": "depthseg.engine.task",
    "InitSource": "depthseg.engine.checkpoint",
    "Task": "depthseg.engine.task",
    "FitResult": "depthseg.engine.trainer",
    "NonFiniteLossError": "depthseg.engine.trainer",
    "fit": "depthseg.engine.trainer",
}

__all__ = ["TOTAL", "ConfigError", "FitResult", "InitSource", "NonFiniteLossError", "Task", "TrainConfig", "fit",
           "load_config"]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
