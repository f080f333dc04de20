"""The training task of the segmenters on the engine (``depthseg.engine``): stages 1, 2 and 3.

One task serves every architecture (:mod:`depthseg.segmentation.architectures`, picked by ``model.arch``): it
asks the architecture for the network, the inputs, the checkpoints that start a run (each checked when the task
is made, so that a run fails before it starts), the parameter groups and the losses beside the segmentation loss
(cross-entropy on the output and the two auxiliary heads).

* Stage 1: AdapNet++ on RGB, or on the encoded depth of a depth source (``model.arch: adapnet_pp``).
* Stage 2: SSMA (``model.arch: ssma``) from two stage-1 experts, frozen or fine-tuned.
* Stage 3: SCADC feeding SSMA (``model.arch: scadc_ssma``), with SCADC's loss beside the segmentation loss; its
  terms are logged as ``seg/...`` and ``depth/...``.

Validation (every ``train.val_every`` steps): ``val/miou`` and ``val/pixel_accuracy`` on ``data.val_split``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import nn
from torch.utils.data import Dataset

from depthseg.engine.task import TOTAL
from depthseg.errors import DepthsegError
from depthseg.segmentation.architectures import architecture
from depthseg.segmentation.checkpoint import read_checkpoint
from depthseg.segmentation.config import SegConfig
from depthseg.segmentation.dataset import SegmentationDataset
from depthseg.segmentation.losses import SegmentationLoss
from depthseg.segmentation.metrics import SegMetrics


class SegmentationTask:
    """The training of a :class:`SegConfig`'s segmenter.

    Raises:
        DepthsegError: a checkpoint that starts the run (``model.init_checkpoint``, ``fusion.*_checkpoint``,
            ``joint.ssma_checkpoint``) that cannot initialise this network (one line naming why).
    """

    def __init__(self, cfg: SegConfig) -> None:
        self.cfg = cfg
        self.architecture = architecture(cfg)
        self._loss = SegmentationLoss(cfg.loss.aux_weights, cfg.loss.class_weights)
        for check in self.architecture.init_checks(cfg):
            _, other = read_checkpoint(check.path)
            problems = check.problems(other)
            if problems:
                raise DepthsegError(f"{check.path}: cannot initialise {check.what}: {'; '.join(problems)}")

    def _dataset(self, split: str, train: bool) -> SegmentationDataset:
        c = self.cfg
        return SegmentationDataset(c.data.root, split, augment=c.augment, train=train,
                                   **self.architecture.dataset_options(c))

    def build_model(self) -> nn.Module:
        return self.architecture.prepare_for_training(self.architecture.build(self.cfg), self.cfg)

    def train_dataset(self) -> Dataset:
        return self._dataset(self.cfg.data.train_split, train=True)

    def init_sources(self) -> list[Any]:
        return self.architecture.init_sources(self.cfg)

    def param_groups(self, model: nn.Module) -> list[dict[str, Any]]:
        return self.architecture.param_groups(self.cfg, model)

    def training_step(self, model: nn.Module, batch: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        out = self.architecture.forward(model, self.cfg, batch)
        terms = self._loss(out, batch["label"])
        extra = self.architecture.extra_losses(self.cfg, out, batch)
        if not extra:
            return terms
        seg_total = terms[TOTAL]
        combined = {**{f"seg/{k}": v for k, v in terms.items() if k != TOTAL}, "seg/total": seg_total.detach()}
        total = seg_total
        for name, (weight, more) in extra.items():
            combined.update({f"{name}/{k}": v.detach() for k, v in more.items()})
            total = total + weight * more[TOTAL]
        combined[TOTAL] = total
        return combined

    def val_dataset(self) -> Dataset | None:
        return self._dataset(self.cfg.data.val_split, train=False) if self.cfg.data.val_split else None

    def val_metrics(self) -> dict[str, SegMetrics]:
        n = self.cfg.model.num_classes
        return {key: SegMetrics(n, score=key) for key in ("miou", "pixel_accuracy")}

    def validation_step(self, model: nn.Module, batch: Mapping[str, torch.Tensor],
                        metrics: Mapping[str, SegMetrics]) -> None:
        pred = self.architecture.forward(model, self.cfg, batch)["out"].argmax(1)
        for metric in metrics.values():
            metric.update(pred, batch["label"])
