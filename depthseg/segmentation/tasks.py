"""The training tasks of the segmenter on the engine (``depthseg.engine``): stages 1, 2 and 3.

* Stage 1: AdapNet++ on RGB, or on the encoded depth of a depth source (``model.arch: adapnet_pp``).
* Stage 2: SSMA (``model.arch: ssma``), its encoders initialised from the two stage-1 experts through the engine's
  ``init_sources`` (key maps ``encoder.`` -> ``rgb_encoder.`` / ``depth_encoder.``), the fusion and decoder new;
  the experts frozen (weights and BatchNorm statistics) or fine-tuned with ``fusion.expert_lr_scale`` times the
  learning rate (parameter groups ``experts`` and ``fusion_decoder``). With ``fusion.decoder_init: rgb`` the decoder
  starts from the RGB expert's (key map ``decoder.`` -> ``decoder.``; a deviation from the released code).
  With ``fusion.second_input: rgb`` (the RGB-only control) both experts are RGB AdapNet++ models and the second
  branch reads the RGB image: the same key maps, no depth loaded.

* Stage 3: SCADC feeding SSMA (``model.arch: scadc_ssma``, :mod:`depthseg.segmentation.joint`), initialised from a
  trained SCADC (key map ``"" -> "scadc."``) and a stage-2 SSMA (``"" -> "ssma."``), trained end to end on the
  segmentation loss plus ``joint.depth_loss_weight`` times SCADC's own loss against ``joint.depth_target``.

Validation (every ``train.val_every`` steps): ``val/miou`` and ``val/pixel_accuracy`` on ``data.val_split``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn
from torch.utils.data import Dataset

from depthseg.errors import DepthsegError
from depthseg.segmentation.build import build_model, dataset_options, forward, read_checkpoint
from depthseg.segmentation.config import SegConfig
from depthseg.segmentation.dataset import SegmentationDataset
from depthseg.segmentation.losses import SegmentationLoss
from depthseg.segmentation.metrics import SegMetrics
from scadc.losses import guide_confidence, scadc_loss

#: stage-2 key maps: a stage-1 AdapNet++'s encoder into SSMA's two encoders
RGB_KEY_MAP = {"encoder.": "rgb_encoder."}
DEPTH_KEY_MAP = {"encoder.": "depth_encoder."}
#: ``fusion.decoder_init: rgb``: the RGB expert's decoder into SSMA's (every AdapNet++ decoder key fits)
DECODER_KEY_MAP = {"decoder.": "decoder."}


def check_expert(path: str, cfg: SegConfig, branch: str) -> None:
    """Refuse a stage-1 checkpoint that cannot initialise this SSMA's ``branch`` (``rgb`` or ``depth``) encoder
    (one line naming why). The ``depth`` branch takes a depth AdapNet++ of the same encoding and source, or with
    ``fusion.second_input: rgb`` an RGB one."""
    _, expert = read_checkpoint(path)
    m, e = cfg.model, expert.model
    reads = "rgb" if branch == "rgb" else cfg.fusion.second_input
    problems = []
    if e.arch != "adapnet_pp" or e.input != reads:
        hint = ""
        if branch == "depth" and e.arch == "adapnet_pp":
            hint = (" (two RGB experts need fusion.second_input=rgb)" if e.input == "rgb" else
                    " (with fusion.second_input rgb the second expert is an RGB AdapNet++)")
        problems.append(f"it is a {e.arch} on {expert.modality}, not an AdapNet++ on {reads}{hint}")
    for key in ("backbone", "width", "rates", "aspp_rates"):
        if getattr(e, key) != getattr(m, key):
            problems.append(f"model.{key} {getattr(e, key)!r} != {getattr(m, key)!r}")
    if reads == "depth" and expert.depth != cfg.depth:
        problems.append(f"its depth encoding differs ({expert.depth.describe()} vs {cfg.depth.describe()})")
    if reads == "depth" and expert.data.depth_source != cfg.data.depth_source:
        problems.append(f"data.depth_source {expert.data.depth_source!r} != {cfg.data.depth_source!r}")
    if problems:
        raise DepthsegError(f"{path}: cannot initialise the {branch} expert: {'; '.join(problems)}")


def check_same_model(path: str, cfg: SegConfig) -> None:
    """Refuse a ``model.init_checkpoint`` of another architecture or input (one line naming the differences)."""
    _, other = read_checkpoint(path)
    keys = ("arch", "input", "backbone", "width", "rates", "aspp_rates", "num_classes")
    diff = [f"model.{k} {getattr(other.model, k)!r} != {getattr(cfg.model, k)!r}" for k in keys
            if getattr(other.model, k) != getattr(cfg.model, k)]
    if cfg.model.arch == "ssma" and other.fusion.second_input != cfg.fusion.second_input:
        diff.append(f"fusion.second_input {other.fusion.second_input!r} != {cfg.fusion.second_input!r}")
    elif cfg.modality != "rgb" and other.depth.channels != cfg.depth.channels:
        diff.append(f"depth channels {other.depth.channels} != {cfg.depth.channels}")
    if diff:
        raise DepthsegError(f"{path}: cannot initialise this model (model.init_checkpoint): {'; '.join(diff)}")


def check_stage2(path: str, cfg: SegConfig) -> None:
    """Refuse a ``joint.ssma_checkpoint`` that is not a stage-2 SSMA of this backbone and depth encoding."""
    _, other = read_checkpoint(path)
    problems = []
    if other.model.arch != "ssma":
        problems.append(f"it is a {other.model.arch}, not an ssma")
    elif other.fusion.second_input != "depth":
        problems.append(f"its second branch reads {other.fusion.second_input} (fusion.second_input), not depth")
    for key in ("backbone", "width", "rates", "aspp_rates", "num_classes"):
        if getattr(other.model, key) != getattr(cfg.model, key):
            problems.append(f"model.{key} {getattr(other.model, key)!r} != {getattr(cfg.model, key)!r}")
    if other.depth.name != cfg.depth.name:
        problems.append(f"it was trained on {other.depth.name}, this network encodes SCADC's depth as "
                        f"{cfg.depth.name}")
    if problems:
        raise DepthsegError(f"{path}: cannot initialise stage 3's SSMA (joint.ssma_checkpoint): {'; '.join(problems)}")


class SegmentationTask:
    """Stage 1 (AdapNet++) or stage 2 (SSMA) training of a :class:`SegConfig`."""

    def __init__(self, cfg: SegConfig) -> None:
        self.cfg = cfg
        self._loss = SegmentationLoss(cfg.loss.aux_weights, cfg.loss.class_weights)
        if cfg.model.init_checkpoint:
            check_same_model(cfg.model.init_checkpoint, cfg)
        if cfg.model.arch == "scadc_ssma" and cfg.joint.ssma_checkpoint:
            check_stage2(cfg.joint.ssma_checkpoint, cfg)
        if cfg.model.arch == "ssma":
            for path, modality in ((cfg.fusion.rgb_checkpoint, "rgb"), (cfg.fusion.depth_checkpoint, "depth")):
                if path:
                    check_expert(path, cfg, modality)

    def _dataset(self, split: str, train: bool) -> SegmentationDataset:
        c = self.cfg
        return SegmentationDataset(c.data.root, split, augment=c.augment, train=train, **dataset_options(c))

    def build_model(self) -> nn.Module:
        model = build_model(self.cfg)
        if self.cfg.model.arch == "ssma" and self.cfg.fusion.experts == "frozen":
            model.freeze_experts()
        return model

    def train_dataset(self) -> Dataset:
        return self._dataset(self.cfg.data.train_split, train=True)

    def init_sources(self) -> list[Any]:
        from depthseg.engine.checkpoint import InitSource

        f = self.cfg.fusion
        sources = []
        if self.cfg.model.init_checkpoint:  # every weight, e.g. from a Cityscapes pretraining
            sources.append(InitSource(self.cfg.model.init_checkpoint, {"": ""}))
        if self.cfg.model.arch == "scadc_ssma":
            j = self.cfg.joint
            if j.scadc_checkpoint:
                sources.append(InitSource(j.scadc_checkpoint, {"": "scadc."}))
            if j.ssma_checkpoint:
                sources.append(InitSource(j.ssma_checkpoint, {"": "ssma."}))
            return sources
        if self.cfg.model.arch != "ssma":
            return sources
        if f.rgb_checkpoint:
            sources.append(InitSource(str(Path(f.rgb_checkpoint)), RGB_KEY_MAP))
            if f.decoder_init == "rgb":
                sources.append(InitSource(str(Path(f.rgb_checkpoint)), DECODER_KEY_MAP))
        if f.depth_checkpoint:
            sources.append(InitSource(str(Path(f.depth_checkpoint)), DEPTH_KEY_MAP))
        return sources

    def param_groups(self, model: nn.Module) -> list[dict[str, Any]]:
        if self.cfg.model.arch != "ssma":
            return [{"params": [p for p in model.parameters() if p.requires_grad], "name": "all"}]
        # stage 3 trains everything at one rate (scadc and ssma as one network)
        model = getattr(model, "module", model)  # unwrapped (DistributedDataParallel)
        # frozen experts stay in eval mode through train() by themselves (ssma.SSMA.freeze_experts)
        experts = [p for enc in (model.rgb_encoder, model.depth_encoder) for p in enc.parameters()]
        ids = {id(p) for p in experts}
        rest = [p for p in model.parameters() if id(p) not in ids and p.requires_grad]
        groups = [{"params": rest, "name": "fusion_decoder", "lr_scale": 1.0}]
        if self.cfg.fusion.experts == "finetune":
            groups.append({"params": experts, "name": "experts", "lr_scale": self.cfg.fusion.expert_lr_scale})
        return groups

    def training_step(self, model: nn.Module, batch: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        out = forward(model, self.cfg, batch)  # type: ignore[arg-type]
        terms = self._loss(out, batch["label"])
        if self.cfg.model.arch == "scadc_ssma":
            s = self.cfg.joint.scadc
            guide = guide_confidence(batch["sparse"], s.guide_sigma)
            depth = scadc_loss(out["scadc"], batch["depth_gt"], guide, pixels=s.confidence_loss,
                               confidence_weight=s.confidence_loss_weight)
            seg_total = terms["total"]
            terms = {**{f"seg/{k}": v for k, v in terms.items() if k != "total"}, "seg/total": seg_total.detach(),
                     **{f"depth/{k}": v.detach() for k, v in depth.items()}}
            terms["total"] = seg_total + self.cfg.joint.depth_loss_weight * depth["total"]
        return terms

    def val_dataset(self) -> Dataset | None:
        return self._dataset(self.cfg.data.val_split, train=False) if self.cfg.data.val_split else None

    def val_metrics(self) -> dict[str, SegMetrics]:
        n = self.cfg.model.num_classes
        return {key: SegMetrics(n, score=key) for key in ("miou", "pixel_accuracy")}

    def validation_step(self, model: nn.Module, batch: Mapping[str, torch.Tensor],
                        metrics: Mapping[str, SegMetrics]) -> None:
        pred = forward(model, self.cfg, batch)["out"].argmax(1)  # type: ignore[arg-type]
        for metric in metrics.values():
            metric.update(pred, batch["label"])
