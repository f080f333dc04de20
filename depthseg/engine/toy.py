"""A tiny regression task to smoke-test the engine (and a cluster set-up) without KITTI, SCADC or SSMA.

The model is ``Linear(in, hidden) -> BatchNorm1d | identity -> ReLU -> Dropout -> Linear(hidden, 1)`` (a few
hundred parameters); the data are ``y = x @ w + 0.1 * noise`` with fixed ``x, w`` from the data seed and a random
input jitter drawn in ``__getitem__`` (an augmentation, so the per-sample seeding of the engine is exercised).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Literal

import torch
import torch.nn.functional as F  # noqa: N812 (the PyTorch convention)
from torch import nn
from torch.utils.data import Dataset
from torchmetrics import MeanSquaredError, Metric

from depthseg.engine.config import TrainConfig
from depthseg.engine.task import TOTAL


@dataclasses.dataclass(frozen=True)
class ToyModelConfig:
    """The ``toy:`` section.

    Attributes:
        samples: training samples. val_samples: validation samples. inputs: features a sample. hidden: width.
        norm: ``batch`` (BatchNorm1d) or ``none``. dropout: dropout probability. jitter: std of the input
            augmentation. data_seed: seed of the synthetic data (independent of ``train.seed``).
        nan_at_step: make the loss NaN from this step of the process on (0 = never; tests the NaN stop).
    """

    samples: int = 64
    val_samples: int = 32
    inputs: int = 4
    hidden: int = 8
    norm: Literal["batch", "none"] = "batch"
    dropout: float = 0.0
    jitter: float = 0.05
    data_seed: int = 1234
    nan_at_step: int = 0


@dataclasses.dataclass(frozen=True)
class ToyConfig:
    """A complete toy config: the engine's ``train`` section and the ``toy`` section."""

    train: TrainConfig = dataclasses.field(default_factory=TrainConfig)
    toy: ToyModelConfig = dataclasses.field(default_factory=ToyModelConfig)


class ToyRegression(Dataset):
    """``x [inputs] float``, ``y [1] float`` samples; ``x`` gets Gaussian jitter of std ``jitter`` when read."""

    def __init__(self, n: int, inputs: int, jitter: float, seed: int) -> None:
        g = torch.Generator().manual_seed(seed)
        self.x = torch.randn(n, inputs, generator=g)
        w = torch.linspace(-1.0, 1.0, inputs)
        self.y = (self.x @ w + 0.1 * torch.randn(n, generator=g)).unsqueeze(1)
        self.jitter = jitter

    def __len__(self) -> int:
        return len(self.x)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        x = self.x[i] + self.jitter * torch.randn_like(self.x[i]) if self.jitter else self.x[i]
        return {"x": x, "y": self.y[i]}


class ToyNet(nn.Sequential):
    """A two-layer perceptron with an optional BatchNorm and dropout."""

    def __init__(self, inputs: int, hidden: int, norm: str, dropout: float) -> None:
        super().__init__(nn.Linear(inputs, hidden), nn.BatchNorm1d(hidden) if norm == "batch" else nn.Identity(),
                         nn.ReLU(), nn.Dropout(dropout), nn.Linear(hidden, 1))


class ToyTask:
    """The toy task: MSE regression, validated by MSE and RMSE on a held-out synthetic set."""

    def __init__(self, cfg: ToyModelConfig) -> None:
        self.cfg = cfg
        self._step = 0

    def build_model(self) -> nn.Module:
        return ToyNet(self.cfg.inputs, self.cfg.hidden, self.cfg.norm, self.cfg.dropout)

    def train_dataset(self) -> Dataset:
        return ToyRegression(self.cfg.samples, self.cfg.inputs, self.cfg.jitter, self.cfg.data_seed)

    def training_step(self, model: nn.Module, batch: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        self._step += 1
        pred = model(batch["x"])
        mse = F.mse_loss(pred, batch["y"])
        l1 = F.l1_loss(pred.detach(), batch["y"])  # logged only
        if self.cfg.nan_at_step and self._step >= self.cfg.nan_at_step:
            mse = mse * math.nan
        return {TOTAL: mse, "mse": mse.detach(), "l1": l1}

    def val_dataset(self) -> Dataset:
        return ToyRegression(self.cfg.val_samples, self.cfg.inputs, 0.0, self.cfg.data_seed + 1)

    def val_metrics(self) -> dict[str, Metric]:
        return {"mse": MeanSquaredError(), "rmse": MeanSquaredError(squared=False)}

    def validation_step(self, model: nn.Module, batch: Mapping[str, torch.Tensor],
                        metrics: Mapping[str, Metric]) -> None:
        pred = model(batch["x"])
        for metric in metrics.values():
            metric.update(pred, batch["y"])
