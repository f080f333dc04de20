"""The segmenters, one object each: AdapNet++ (stage 1), SSMA (stage 2), SCADC + SSMA (stage 3).

An :class:`Architecture` is everything the code around a segmenter knows of it, for a
:class:`~depthseg.segmentation.config.SegConfig` whose ``model.arch`` names it:

* :meth:`~Architecture.build`: the untrained network (``ssma`` and ``scadc`` builders; the order in which it
  builds its parts is the order in which it draws from torch's RNG, so it is part of its results);
* :meth:`~Architecture.inputs`: the batch keys it reads, in the order of its ``forward`` arguments
  (``rgb``, ``depth``, ``stereo``, ``lidar``, ``sparse``: :mod:`depthseg.segmentation.dataset`'s keys; a key may
  come twice: an SSMA of two RGB branches reads ``("rgb", "rgb")``), and :meth:`~Architecture.dataset_options`,
  what the dataset must read for them;
* :meth:`~Architecture.forward`: the network on a batch, the one place a batch becomes arguments;
* :meth:`~Architecture.init_sources` and :meth:`~Architecture.init_checks`: the checkpoints that start a run and
  what each must be; :meth:`~Architecture.param_groups`; :meth:`~Architecture.extra_losses` (beside the
  segmentation loss).

:data:`ARCHITECTURES` maps ``model.arch`` to its object; :func:`architecture` picks a config's. Training
(:mod:`~depthseg.segmentation.tasks`), the checkpoint loader (:mod:`~depthseg.segmentation.checkpoint`),
inference and export ask these objects, so that a new segmenter is a new class here, plus its name in
``ModelConfig.arch`` (and, if it reads a new combination of inputs, :attr:`SegConfig.modality` and the config's
consistency checks, which stay with the config: it does not import the models).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

import ssma
from depthseg.engine.checkpoint import InitSource
from depthseg.errors import DepthsegError
from depthseg.segmentation.config import SegConfig
from depthseg.segmentation.joint import SCADCSSMA
from scadc import build_scadc
from scadc.losses import guide_confidence, scadc_loss

#: channels of each batch key with a fixed width (``depth``: the config's encoding, ``depth.channels``).
INPUT_CHANNELS = {"rgb": 3, "stereo": 1, "lidar": 1, "sparse": 1}

#: stage-2 key maps: a stage-1 AdapNet++'s encoder into SSMA's two encoders
RGB_KEY_MAP = {"encoder.": "rgb_encoder."}
DEPTH_KEY_MAP = {"encoder.": "depth_encoder."}
#: ``fusion.decoder_init: rgb``: the RGB expert's decoder into SSMA's (every AdapNet++ decoder key fits)
DECODER_KEY_MAP = {"decoder.": "decoder."}


@dataclasses.dataclass(frozen=True)
class InitCheck:
    """A ``train-seg`` checkpoint that starts a run, and what it must be.

    Attributes:
        path: the checkpoint. what: what it initialises, for the refusal (``the rgb expert``).
        problems: ``problems(its config)`` -> why it cannot (empty: it can).
    """

    path: str
    what: str
    problems: Callable[[SegConfig], list[str]]


class Architecture:
    """The common part; one subclass per ``model.arch`` (see the module doc)."""

    #: ``model.arch``; a short name for messages
    name = ""
    title = ""

    def build(self, cfg: SegConfig, *, backbone_weights: bool = True) -> nn.Module:
        """The untrained network of ``cfg``; ``backbone_weights=False`` skips ``model.weights_backbone`` (a
        checkpoint is loaded over it). The RNG draws are the same either way.

        Raises:
            DepthsegError: ``model.weights_backbone: imagenet`` on an offline machine without the cached weights.
        """
        weights = "imagenet" if backbone_weights and cfg.model.weights_backbone == "imagenet" else None
        try:
            return self._build(cfg, _builder_args(cfg, weights))
        except ssma.WeightsUnavailableError as e:
            raise DepthsegError(f"model.weights_backbone=imagenet: {e}") from None

    def _build(self, cfg: SegConfig, common: dict[str, Any]) -> nn.Module:
        raise NotImplementedError

    def prepare_for_training(self, model: nn.Module, cfg: SegConfig) -> nn.Module:
        """The built network as training starts it (e.g. experts frozen)."""
        return model

    def inputs(self, cfg: SegConfig) -> tuple[str, ...]:
        """The batch keys the network reads, in the order of its arguments."""
        raise NotImplementedError

    def input_channels(self, cfg: SegConfig) -> tuple[int, ...]:
        """Channels of each of :meth:`inputs` (``[B, C, H, W]`` tensors)."""
        return tuple(cfg.depth.channels if key == "depth" else INPUT_CHANNELS[key] for key in self.inputs(cfg))

    def forward(self, model: nn.Module, cfg: SegConfig, batch: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The network on a batch (keys as :class:`~depthseg.segmentation.dataset.SegmentationDataset`'s):
        ``{"out": [B, classes, H, W] logits, ...}`` (``aux_4``, ``aux_8`` in training; stage 3 adds SCADC's)."""
        return model(*(batch[key] for key in self.inputs(cfg)))

    def completion_maps(self, cfg: SegConfig) -> dict[str, str] | None:
        """The raw maps a network with SCADC inside reads (``stereo``, ``lidar``, ``sparse`` -> dataset map, as
        :func:`depthseg.segmentation.dataset.raw_map_path` names them); None for the others."""
        return None

    def dataset_options(self, cfg: SegConfig) -> dict[str, Any]:
        """The :class:`~depthseg.segmentation.dataset.SegmentationDataset` arguments for the network's inputs."""
        return {"modality": cfg.modality, "depth_source": cfg.data.depth_source, "encoding": cfg.depth}

    def depth_source(self, cfg: SegConfig) -> str:
        """The depth source folder the network's ``depth`` input came from in training ("" when it reads none)."""
        return cfg.data.depth_source if "depth" in self.inputs(cfg) else ""

    def record(self, cfg: SegConfig) -> dict[str, Any]:
        """What an evaluation records of the architecture beside ``arch`` and ``modality``."""
        return {"second_input": None}

    def init_sources(self, cfg: SegConfig) -> list[InitSource]:
        """The weights a fresh run starts from (the engine's ``init_sources`` hook): ``model.init_checkpoint``'s,
        every weight."""
        return [InitSource(cfg.model.init_checkpoint, {"": ""})] if cfg.model.init_checkpoint else []

    def init_checks(self, cfg: SegConfig) -> list[InitCheck]:
        """The ``train-seg`` checkpoints among :meth:`init_sources` and what each must be."""
        if not cfg.model.init_checkpoint:
            return []
        return [InitCheck(cfg.model.init_checkpoint, "this model (model.init_checkpoint)",
                          lambda other: self.same_model_problems(cfg, other))]

    def same_model_problems(self, cfg: SegConfig, other: SegConfig) -> list[str]:
        """Why a checkpoint of config ``other`` is not this network (for ``model.init_checkpoint``)."""
        keys = ("arch", "input", "backbone", "width", "rates", "aspp_rates", "num_classes")
        problems = [f"model.{k} {getattr(other.model, k)!r} != {getattr(cfg.model, k)!r}" for k in keys
                    if getattr(other.model, k) != getattr(cfg.model, k)]
        if cfg.modality != "rgb" and other.depth.channels != cfg.depth.channels:
            problems.append(f"depth channels {other.depth.channels} != {cfg.depth.channels}")
        return problems

    def param_groups(self, cfg: SegConfig, model: nn.Module) -> list[dict[str, Any]]:
        """The optimiser groups (the engine's ``param_groups`` hook): every trainable parameter at one rate."""
        return [{"params": [p for p in model.parameters() if p.requires_grad], "name": "all"}]

    def extra_losses(self, cfg: SegConfig, out: Mapping[str, Any],
                     batch: Mapping[str, torch.Tensor]) -> dict[str, tuple[float, dict[str, torch.Tensor]]]:
        """Losses beside the segmentation loss: name -> (weight, terms with ``total``); none by default."""
        return {}


def _builder_args(cfg: SegConfig, weights_backbone: str | None) -> dict[str, Any]:
    """The keyword arguments every ``ssma`` builder takes from the ``model`` section."""
    m = cfg.model
    return dict(num_classes=m.num_classes, backbone=m.backbone, width=m.width, weights_backbone=weights_backbone,
                rates=m.rates, aspp_rates=tuple(m.aspp_rates), dropout=m.dropout)


class AdapNetPPArchitecture(Architecture):
    """Stage 1: AdapNet++ on RGB or on the encoded depth of ``data.depth_source`` (``model.input``)."""

    name, title = "adapnet_pp", "AdapNet++"

    def _build(self, cfg: SegConfig, common: dict[str, Any]) -> nn.Module:
        return ssma.adapnet_pp(in_channels=3 if cfg.model.input == "rgb" else cfg.depth.channels, **common)

    def inputs(self, cfg: SegConfig) -> tuple[str, ...]:
        return (cfg.model.input,)


class SSMAArchitecture(Architecture):
    """Stage 2: SSMA, its encoders initialised from two stage-1 experts (key maps ``encoder.`` ->
    ``rgb_encoder.`` / ``depth_encoder.``), the fusion and decoder new (or, with ``fusion.decoder_init: rgb``, the
    decoder from the RGB expert's: a deviation from the released code); the experts frozen (weights and BatchNorm
    statistics) or fine-tuned with ``fusion.expert_lr_scale`` times the learning rate (parameter groups
    ``experts`` and ``fusion_decoder``). With ``fusion.second_input: rgb`` (the RGB-only control) both experts are
    RGB AdapNet++ models and the second branch reads the RGB image (a 3-channel second encoder)."""

    name, title = "ssma", "SSMA"

    def _build(self, cfg: SegConfig, common: dict[str, Any]) -> nn.Module:
        return ssma.ssma(depth_channels=3 if cfg.fusion.second_input == "rgb" else cfg.depth.channels, **common)

    def prepare_for_training(self, model: nn.Module, cfg: SegConfig) -> nn.Module:
        if cfg.fusion.experts == "frozen":
            model.freeze_experts()
        return model

    def inputs(self, cfg: SegConfig) -> tuple[str, ...]:
        return ("rgb", cfg.fusion.second_input)

    def record(self, cfg: SegConfig) -> dict[str, Any]:
        return {"second_input": cfg.fusion.second_input}

    def init_sources(self, cfg: SegConfig) -> list[InitSource]:
        f = cfg.fusion
        sources = super().init_sources(cfg)
        if f.rgb_checkpoint:
            sources.append(InitSource(str(Path(f.rgb_checkpoint)), RGB_KEY_MAP))
            if f.decoder_init == "rgb":
                sources.append(InitSource(str(Path(f.rgb_checkpoint)), DECODER_KEY_MAP))
        if f.depth_checkpoint:
            sources.append(InitSource(str(Path(f.depth_checkpoint)), DEPTH_KEY_MAP))
        return sources

    def init_checks(self, cfg: SegConfig) -> list[InitCheck]:
        checks = super().init_checks(cfg)
        for path, branch in ((cfg.fusion.rgb_checkpoint, "rgb"), (cfg.fusion.depth_checkpoint, "depth")):
            if path:
                checks.append(InitCheck(path, f"the {branch} expert",
                                        lambda expert, branch=branch: self.expert_problems(cfg, branch, expert)))
        return checks

    def expert_problems(self, cfg: SegConfig, branch: str, expert: SegConfig) -> list[str]:
        """Why a stage-1 checkpoint (config ``expert``) cannot initialise this SSMA's ``branch`` (``rgb`` or
        ``depth``) encoder. The ``depth`` branch takes a depth AdapNet++ of the same encoding and source, or with
        ``fusion.second_input: rgb`` an RGB one."""
        m, e = cfg.model, expert.model
        reads = "rgb" if branch == "rgb" else cfg.fusion.second_input
        problems = []
        if e.arch != AdapNetPPArchitecture.name or e.input != reads:
            hint = ""
            if branch == "depth" and e.arch == AdapNetPPArchitecture.name:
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
        return problems

    def same_model_problems(self, cfg: SegConfig, other: SegConfig) -> list[str]:
        problems = super().same_model_problems(cfg, other)
        if other.fusion.second_input != cfg.fusion.second_input:
            problems.append(f"fusion.second_input {other.fusion.second_input!r} != {cfg.fusion.second_input!r}")
        return problems

    def param_groups(self, cfg: SegConfig, model: nn.Module) -> list[dict[str, Any]]:
        model = getattr(model, "module", model)  # unwrapped (DistributedDataParallel)
        # frozen experts stay in eval mode through train() by themselves (ssma.SSMA.freeze_experts)
        experts = [p for enc in (model.rgb_encoder, model.depth_encoder) for p in enc.parameters()]
        ids = {id(p) for p in experts}
        rest = [p for p in model.parameters() if id(p) not in ids and p.requires_grad]
        groups = [{"params": rest, "name": "fusion_decoder", "lr_scale": 1.0}]
        if cfg.fusion.experts == "finetune":
            groups.append({"params": experts, "name": "experts", "lr_scale": cfg.fusion.expert_lr_scale})
        return groups


class SCADCSSMAArchitecture(Architecture):
    """Stage 3: SCADC feeding SSMA as one network (:class:`~depthseg.segmentation.joint.SCADCSSMA`), initialised
    from a trained SCADC (key map ``"" -> "scadc."``) and a stage-2 SSMA (``"" -> "ssma."``), trained end to end,
    every weight at one rate, on the segmentation loss plus ``joint.depth_loss_weight`` times SCADC's own loss
    against ``joint.depth_target``. It reads the raw SCADC inputs, not an encoded depth map."""

    name, title = "scadc_ssma", "SCADC + SSMA"

    def _build(self, cfg: SegConfig, common: dict[str, Any]) -> nn.Module:
        return SCADCSSMA(build_scadc(cfg.joint.scadc), ssma.ssma(depth_channels=cfg.depth.channels, **common),
                         cfg.depth)

    def inputs(self, cfg: SegConfig) -> tuple[str, ...]:
        return ("rgb", "stereo", "lidar", "sparse")

    def completion_maps(self, cfg: SegConfig) -> dict[str, str]:
        j = cfg.joint
        return {"stereo": f"depth/{j.stereo}", "lidar": f"depth/{j.lidar}", "sparse": "velodyne_raw"}

    def dataset_options(self, cfg: SegConfig) -> dict[str, Any]:
        return {"modality": "rgb", "depth_source": "", "encoding": cfg.depth,
                "raw_maps": {**self.completion_maps(cfg), "depth_gt": cfg.joint.depth_target},
                "optional_maps": ("depth_gt",)}

    def init_sources(self, cfg: SegConfig) -> list[InitSource]:
        j = cfg.joint
        sources = super().init_sources(cfg)
        if j.scadc_checkpoint:  # a train-depth checkpoint or a plain SCADC state dict
            sources.append(InitSource(j.scadc_checkpoint, {"": "scadc."}))
        if j.ssma_checkpoint:
            sources.append(InitSource(j.ssma_checkpoint, {"": "ssma."}))
        return sources

    def init_checks(self, cfg: SegConfig) -> list[InitCheck]:
        checks = super().init_checks(cfg)
        if cfg.joint.ssma_checkpoint:
            checks.append(InitCheck(cfg.joint.ssma_checkpoint, "stage 3's SSMA (joint.ssma_checkpoint)",
                                    lambda other: self.stage2_problems(cfg, other)))
        return checks

    def stage2_problems(self, cfg: SegConfig, other: SegConfig) -> list[str]:
        """Why a checkpoint (config ``other``) is not a stage-2 SSMA of this backbone and depth encoding."""
        problems = []
        if other.model.arch != SSMAArchitecture.name:
            problems.append(f"it is a {other.model.arch}, not an ssma")
        elif other.fusion.second_input != "depth":
            problems.append(f"its second branch reads {other.fusion.second_input} (fusion.second_input), not depth")
        for key in ("backbone", "width", "rates", "aspp_rates", "num_classes"):
            if getattr(other.model, key) != getattr(cfg.model, key):
                problems.append(f"model.{key} {getattr(other.model, key)!r} != {getattr(cfg.model, key)!r}")
        if other.depth.name != cfg.depth.name:
            problems.append(f"it was trained on {other.depth.name}, this network encodes SCADC's depth as "
                            f"{cfg.depth.name}")
        return problems

    def extra_losses(self, cfg: SegConfig, out: Mapping[str, Any],
                     batch: Mapping[str, torch.Tensor]) -> dict[str, tuple[float, dict[str, torch.Tensor]]]:
        s = cfg.joint.scadc
        guide = guide_confidence(batch["sparse"], s.guide_sigma)
        depth = scadc_loss(out["scadc"], batch["depth_gt"], guide, pixels=s.confidence_loss,
                           confidence_weight=s.confidence_loss_weight)
        return {"depth": (cfg.joint.depth_loss_weight, depth)}


#: ``model.arch`` -> its architecture.
ARCHITECTURES: dict[str, Architecture] = {a.name: a for a in (AdapNetPPArchitecture(), SSMAArchitecture(),
                                                                   SCADCSSMAArchitecture())}


def architecture(cfg: SegConfig) -> Architecture:
    """The architecture of ``cfg`` (its ``model.arch``)."""
    return ARCHITECTURES[cfg.model.arch]
