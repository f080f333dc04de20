"""SCADC depth completion as a task of the training engine (``depthseg train-depth``).

The config has three sections: ``train`` (the engine's :class:`~depthseg.engine.config.TrainConfig`), ``model``
(:class:`scadc.SCADCConfig`, which also holds the loss choices: guide sigma, masked or all-pixel Lc) and ``data``
(:class:`~depthseg.completion.data.ScadcDataConfig`). Every loss term (``l1``, ``l2``, ``l3``, ``lc``) is logged.
Validation (engine hooks ``val_dataset`` / ``val_metrics`` / ``validation_step``) reports the RMSE of SCADC and of
its two inputs for the whole frame, the lower and the upper scene (``val/rmse/lower``, ``val/rmse_stereo/upper``,
...), and a summary of the confidence map (``val/confidence/std``, ``/lower``, ``/upper``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path

import torch
from torch import nn
from torch.utils.data import Dataset
from torchmetrics import Metric

from depthseg.completion.data import ScadcDataConfig, ScadcFrames
from depthseg.completion.metrics import ConfidenceSummary, RegionRMSE
from depthseg.engine.checkpoint import load_weights_only
from depthseg.engine.config import TrainConfig
from depthseg.engine.task import TOTAL
from depthseg.errors import DepthsegError
from scadc import SCADCConfig, build_scadc
from scadc.losses import scadc_loss


@dataclasses.dataclass(frozen=True)
class ScadcPostConfig:
    """The ``post:`` section: what ``train-depth`` does after a completed run.

    Attributes:
        recalibrate_bn: re-estimate the BatchNorm statistics over the training frames with the final weights and
            write ``checkpoints/recalibrated.pt`` (:mod:`depthseg.completion.recalibrate`).
    """

    recalibrate_bn: bool = False


@dataclasses.dataclass(frozen=True)
class ScadcTrainConfig:
    """A complete SCADC training config."""

    train: TrainConfig = dataclasses.field(default_factory=TrainConfig)
    model: SCADCConfig = dataclasses.field(default_factory=SCADCConfig)
    data: ScadcDataConfig = dataclasses.field(default_factory=ScadcDataConfig)
    post: ScadcPostConfig = dataclasses.field(default_factory=ScadcPostConfig)


def model_from_config(config: Mapping) -> nn.Module:
    """The (untrained) network of a checkpoint's ``config`` dict (its ``model`` section)."""
    return build_scadc(SCADCConfig.from_dict(dict(config["model"])))


def network_of_checkpoint(state: Mapping) -> nn.Module:
    """The network of a loaded ``train-depth`` checkpoint dict with its weights (strict), on the CPU.

    Raises:
        DepthsegError: the dict is not a train-depth checkpoint (needs ``config`` with a ``model`` section and
            ``model`` weights that fit it; the first line of the reason).
    """
    try:
        config = state["config"]
        model = model_from_config(config)
        model.load_state_dict(state["model"], strict=True)
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        first = str(e).strip().splitlines()[0][:200] if str(e).strip() else type(e).__name__
        raise DepthsegError(f"not a depthseg train-depth checkpoint ({first})") from None
    return model


def load_trained(path: str | Path) -> tuple[nn.Module, dict]:
    """The network of a ``train-depth`` checkpoint with its weights (strict), on the CPU, and the checkpoint dict
    (its ``config``, ``step``, ...): SCADC's one checkpoint loader (the ``scadc`` depth source, the export).

    Raises:
        DepthsegError: ``path`` is not a train-depth checkpoint (naming it and the first line of the reason).
    """
    state = load_weights_only(path)
    if not isinstance(state, Mapping):
        raise DepthsegError(f"{path}: not a depthseg train-depth checkpoint (a {type(state).__name__})")
    try:
        return network_of_checkpoint(state), state
    except DepthsegError as e:
        raise DepthsegError(f"{path}: {e}") from None


class ScadcTask:
    """The engine task: SCADC on ``(stereo, lidar, sparse)`` samples, loss L1 + ... + Ls + Lc."""

    def __init__(self, config: ScadcTrainConfig) -> None:
        self.config = config

    def build_model(self) -> nn.Module:
        return build_scadc(self.config.model)

    def train_dataset(self) -> Dataset:
        ds = ScadcFrames(self.config.data, self.config.data.train_split, train=True,
                         guide_sigma=self.config.model.guide_sigma)
        print(f"train-depth: {len(ds)} training frames from {self.config.data.root} "
              f"({ds.excluded} of validation drives excluded, {ds.without_target} without {self.config.data.target})",
              flush=True)
        return ds

    def training_step(self, model: nn.Module, batch: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        out = model(batch["stereo"], batch["lidar"], batch["sparse"])
        m = self.config.model
        terms = scadc_loss(out, batch["target"], batch["guide"], pixels=m.confidence_loss,
                           confidence_weight=m.confidence_loss_weight)
        return {k: (v if k == TOTAL else v.detach()) for k, v in terms.items()}

    def val_dataset(self) -> Dataset | None:
        if not self.config.data.val_split:
            return None
        return ScadcFrames(self.config.data, self.config.data.val_split, train=False,
                           guide_sigma=self.config.model.guide_sigma)

    def val_metrics(self) -> dict[str, Metric]:
        return {"rmse": RegionRMSE(), "rmse_stereo": RegionRMSE(), "rmse_lidar": RegionRMSE(),
                "confidence": ConfidenceSummary()}

    def validation_step(self, model: nn.Module, batch: Mapping[str, torch.Tensor],
                        metrics: Mapping[str, Metric]) -> None:
        out = model(batch["stereo"], batch["lidar"], batch["sparse"])
        upper, target = batch["upper"], batch["target"]
        metrics["rmse"].update(out.depth, target, upper)
        metrics["rmse_stereo"].update(batch["stereo"], target, upper)
        metrics["rmse_lidar"].update(batch["lidar"], target, upper)
        metrics["confidence"].update(out.confidence, upper)
