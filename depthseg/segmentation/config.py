"""The segmentation training config (``depthseg train-seg``): frozen dataclasses, one section each.

One class serves every stage: ``model.arch`` picks AdapNet++ (stage 1, on ``model.input`` RGB or depth) or SSMA
(stage 2, initialised from the two experts of ``fusion``; ``fusion.second_input: rgb`` makes it the RGB-only
control of two RGB experts). Every YAML file under ``configs/`` lists every key.
"""

from __future__ import annotations

import dataclasses
import types
from collections.abc import Mapping
from typing import Any, Literal

from depthseg.completion.inputs import DEFAULT_LIDAR, DEFAULT_STEREO
from depthseg.encodings import DepthEncoding
from depthseg.engine.config import ConfigError, TrainConfig
from depthseg.segmentation.transforms import AugmentConfig
from scadc import SCADCConfig

ARCHS = ("adapnet_pp", "ssma", "scadc_ssma")
BACKBONES = ("resnet50", "resnet34", "resnet18")


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """The ``model:`` section.

    Attributes:
        arch: ``adapnet_pp`` (one modality), ``ssma`` (RGB + depth, or RGB twice with ``fusion.second_input:
            rgb``) or ``scadc_ssma`` (stage 3: SCADC's depth into SSMA, end to end; see the ``joint`` section).
        input: what an ``adapnet_pp`` reads: ``rgb`` or ``depth`` (the encoded depth of ``data.depth_source``).
        backbone: ``resnet50`` (the paper's), ``resnet34`` or ``resnet18`` (light CPU presets).
        width: channel multiplier of every layer (1.0 = the paper's).
        weights_backbone: ``imagenet`` (torchvision's ImageNet body weights, also for the depth expert as the
            authors did) or ``none`` (torchvision's name; the old key ``weights`` is refused naming this one).
        rates: multiscale dilation rates, ``released`` (all 2) or ``paper``.
        aspp_rates: eASPP rates, (3, 6, 12) or (6, 12, 18) (the 19-class Cityscapes models).
        dropout: dropout after block 4 (0.7).
        num_classes: 19 (Cityscapes / KITTI train ids).
        init_checkpoint: a ``train-seg`` checkpoint of the same architecture whose weights start this run, e.g. a
            Cityscapes pretraining fine-tuned on KITTI (empty = none; only on a fresh start, not on resume).
    """

    arch: Literal["adapnet_pp", "ssma", "scadc_ssma"] = "adapnet_pp"
    input: Literal["rgb", "depth"] = "rgb"
    backbone: Literal["resnet50", "resnet34", "resnet18"] = "resnet50"
    width: float = 1.0
    weights_backbone: Literal["imagenet", "none"] = "imagenet"
    rates: Literal["released", "paper"] = "released"
    aspp_rates: tuple[int, int, int] = (3, 6, 12)
    dropout: float = 0.7
    num_classes: int = 19
    init_checkpoint: str = ""

    #: old key -> new key (refused naming the new one; see depthseg.engine.config); not a field
    RENAMED_KEYS = types.MappingProxyType({"weights": "weights_backbone"})


@dataclasses.dataclass(frozen=True)
class DataConfig:
    """The ``data:`` section.

    Attributes:
        root: the dataset folder (``match-raw`` / ``import-cityscapes`` output).
        train_split: split of the training frames. val_split: split validated on during training (empty = none).
        depth_source: folder under ``depth/`` the depth input comes from (depth and RGB-D models); empty for a
            model that reads RGB only (an RGB AdapNet++, an SSMA with ``fusion.second_input: rgb``).
    """

    root: str = "kitti_rgbd"
    train_split: str = "train"
    val_split: str = "val"
    depth_source: str = ""


@dataclasses.dataclass(frozen=True)
class LossConfig:
    """The ``loss:`` section: cross-entropy (ignore 255) on the output and the two auxiliary heads.

    Attributes:
        aux_weights: weights of the 1/4 and 1/8 auxiliary losses (0.6, 0.5).
        class_weights: 19 per-class weights, or empty for none.
    """

    aux_weights: tuple[float, float] = (0.6, 0.5)
    class_weights: tuple[float, ...] = ()


@dataclasses.dataclass(frozen=True)
class FusionConfig:
    """The ``fusion:`` section (SSMA, stage 2).

    Attributes:
        rgb_checkpoint, depth_checkpoint: stage-1 AdapNet++ checkpoints whose encoders initialise SSMA's
            (empty: no initialisation, e.g. for a smoke test).
        experts: ``frozen`` (the released protocol: the experts' weights and BatchNorm statistics fixed) or
            ``finetune`` (the published protocol: trained with ``expert_lr_scale`` times the learning rate).
        expert_lr_scale: learning-rate factor of the experts when fine-tuned (0.1).
        decoder_init: ``none`` (the released code: the fused decoder starts from scratch) or ``rgb`` (a deviation:
            the decoder starts from the RGB expert's decoder, whose every weight fits SSMA's; only SSMA's skip
            gates start new), so that the fusion starts near the RGB expert instead of below it.
        second_input: what SSMA's second ("depth") branch reads: ``depth`` (the encoded depth of
            ``data.depth_source``, the RGB-D model) or ``rgb`` (the RGB image again: the control of the RGB vs RGB-D
            experiment, whose ``depth_checkpoint`` is a second RGB AdapNet++, e.g. trained with another seed; it
            measures what SSMA's capacity and the ensembling of two experts give without any depth). With ``rgb``
            the model reads no depth: ``data.depth_source`` must be empty and the ``depth`` section is unused.
    """

    rgb_checkpoint: str = ""
    depth_checkpoint: str = ""
    experts: Literal["frozen", "finetune"] = "frozen"
    expert_lr_scale: float = 0.1
    decoder_init: Literal["none", "rgb"] = "none"
    second_input: Literal["depth", "rgb"] = "depth"


@dataclasses.dataclass(frozen=True)
class JointConfig:
    """The ``joint:`` section (stage 3, ``model.arch: scadc_ssma``).

    Attributes:
        scadc_checkpoint: SCADC weights (a ``train-depth`` checkpoint or a plain SCADC state dict) to start from.
        ssma_checkpoint: a stage-2 ``train-seg`` SSMA checkpoint (trained on the same differentiable encoding).
        stereo, lidar: depth source folders of SCADC's stereo and lidar-completion inputs (the names and defaults
            of :mod:`depthseg.completion.inputs`).
        depth_target: ground truth of the depth loss: ``groundtruth`` (KITTI) or ``dense`` (synthetic world);
            frames without it add no depth loss.
        depth_loss_weight: weight of SCADC's loss beside the segmentation loss.
        scadc: the SCADC architecture (the released one by default).
    """

    scadc_checkpoint: str = ""
    ssma_checkpoint: str = ""
    stereo: str = DEFAULT_STEREO
    lidar: str = DEFAULT_LIDAR
    depth_target: Literal["groundtruth", "dense"] = "groundtruth"
    depth_loss_weight: float = 0.1
    scadc: SCADCConfig = dataclasses.field(default_factory=SCADCConfig)

    #: old key -> new key (refused naming the new one; see depthseg.engine.config); not a field
    RENAMED_KEYS = types.MappingProxyType({"stereo_source": "stereo", "lidar_source": "lidar"})


@dataclasses.dataclass(frozen=True)
class SegConfig:
    """A complete segmentation training config."""

    train: TrainConfig = dataclasses.field(default_factory=TrainConfig)
    model: ModelConfig = dataclasses.field(default_factory=ModelConfig)
    data: DataConfig = dataclasses.field(default_factory=DataConfig)
    depth: DepthEncoding = dataclasses.field(default_factory=DepthEncoding)
    augment: AugmentConfig = dataclasses.field(default_factory=AugmentConfig)
    loss: LossConfig = dataclasses.field(default_factory=LossConfig)
    fusion: FusionConfig = dataclasses.field(default_factory=FusionConfig)
    joint: JointConfig = dataclasses.field(default_factory=JointConfig)

    @property
    def modality(self) -> str:
        """``rgb``, ``depth`` or ``rgbd``: what the model reads (``rgb`` for an SSMA of two RGB branches,
        ``fusion.second_input: rgb``; ``rgbd`` for stage 3, whose depth SCADC computes inside)."""
        m = self.model
        if m.arch == "ssma":
            return "rgb" if self.fusion.second_input == "rgb" else "rgbd"
        return "rgbd" if m.arch == "scadc_ssma" else m.input

    def __post_init__(self) -> None:
        m = self.model
        if self.fusion.second_input == "rgb":
            if m.arch != "ssma":
                raise ConfigError(f"fusion.second_input: only an SSMA (model.arch ssma) has a second branch to "
                                  f"feed RGB, not {m.arch}")
            if self.data.depth_source:
                raise ConfigError(f"data.depth_source: an SSMA with fusion.second_input rgb reads no depth; set it "
                                  f"empty (data.depth_source=), not {self.data.depth_source!r}")
        if m.arch == "scadc_ssma":
            if not self.depth.differentiable:
                raise ConfigError(f"depth.name: stage 3 (scadc_ssma) encodes SCADC's depth inside the network and "
                                  f"needs jet or depth, not {self.depth.name}")
            if self.joint.depth_loss_weight < 0:
                raise ConfigError("joint.depth_loss_weight: must be >= 0")
        elif self.modality != "rgb" and not self.data.depth_source:
            raise ConfigError(f"data.depth_source: model {m.arch} ({self.modality}) needs a depth source, e.g. sgbm")
        if self.loss.class_weights and len(self.loss.class_weights) != m.num_classes:
            raise ConfigError(f"loss.class_weights: expected {m.num_classes} values or none, "
                              f"got {len(self.loss.class_weights)}")
        if m.width <= 0 or not 0 <= m.dropout < 1:
            raise ConfigError("model.width must be > 0 and model.dropout in [0, 1)")
        if self.fusion.expert_lr_scale <= 0:
            raise ConfigError("fusion.expert_lr_scale: must be > 0")


def checkpoint_config(config: Any) -> Any:
    """A checkpoint's ``config`` dict with the keys its sections renamed since it was written (each section's
    ``RENAMED_KEYS``: ``model.weights`` -> ``weights_backbone``, ``joint.stereo_source`` -> ``stereo``) under their
    names now: checkpoints are results and stay readable, while a config file with an old key is refused naming the
    new one. Anything but a mapping is returned as it is, for the config loader to refuse."""
    if not isinstance(config, Mapping):
        return config
    out = dict(config)
    for field in dataclasses.fields(SegConfig):
        renames = getattr(field.default_factory, "RENAMED_KEYS", None)
        if renames and isinstance(out.get(field.name), Mapping):
            out[field.name] = {renames.get(k, k): v for k, v in out[field.name].items()}
    return out
