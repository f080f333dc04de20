"""Segmentation models from a config or a checkpoint: the one builder that training, evaluation and export use.

``build_model(cfg)`` maps a :class:`~depthseg.segmentation.config.SegConfig` to the ``ssma`` package's builders;
:func:`model_from_checkpoint` rebuilds a trained model from a ``train-seg`` checkpoint (its ``config`` entry) and
loads its weights strictly. An SSMA of two RGB branches (``fusion.second_input: rgb``) is the same ``ssma.SSMA``
with a 3-channel second encoder, fed the RGB image twice; :class:`SameInput` makes it a one-input model.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

import ssma
from depthseg.encodings import DepthEncoding
from depthseg.engine.config import ConfigError, config_from_dict
from depthseg.errors import DepthsegError
from depthseg.segmentation.config import SegConfig, checkpoint_config
from depthseg.segmentation.dataset import SegmentationDataset
from depthseg.segmentation.joint import SCADCSSMA
from depthseg.segmentation.transforms import AugmentConfig
from scadc import build_scadc


def build_model(cfg: SegConfig) -> nn.Module:
    """The untrained model of a config: ``ssma.adapnet_pp``, ``ssma.ssma`` (second encoder on 3 channels with
    ``fusion.second_input: rgb``) or stage 3's :class:`~depthseg.segmentation.joint.SCADCSSMA`
    (``scadc.build_scadc`` + ``ssma.ssma``)."""
    m = cfg.model
    common = dict(num_classes=m.num_classes, backbone=m.backbone, width=m.width,
                  weights="imagenet" if m.weights == "imagenet" else None, rates=m.rates,
                  aspp_rates=tuple(m.aspp_rates), dropout=m.dropout)
    try:
        if m.arch == "scadc_ssma":
            return SCADCSSMA(build_scadc(cfg.joint.scadc), ssma.ssma(depth_channels=cfg.depth.channels, **common),
                             cfg.depth)
        if m.arch == "ssma":
            return ssma.ssma(depth_channels=3 if cfg.fusion.second_input == "rgb" else cfg.depth.channels, **common)
        return ssma.adapnet_pp(in_channels=3 if m.input == "rgb" else cfg.depth.channels, **common)
    except ssma.WeightsUnavailableError as e:
        raise DepthsegError(f"model.weights=imagenet: {e}") from None


def forward(model: nn.Module, cfg: SegConfig, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Run a model on a batch with the inputs its config says it reads (``rgb``, ``depth`` or both; an SSMA with
    ``fusion.second_input: rgb`` gets ``rgb`` in both branches)."""
    if cfg.model.arch == "scadc_ssma":
        return model(batch["rgb"], batch["stereo"], batch["lidar"], batch["sparse"])
    if cfg.model.arch == "ssma":
        return model(batch["rgb"], batch["rgb"] if cfg.fusion.second_input == "rgb" else batch["depth"])
    return model(batch["rgb"] if cfg.modality == "rgb" else batch["depth"])


def dataset_options(cfg: SegConfig) -> dict[str, Any]:
    """The :class:`SegmentationDataset` arguments a config's model needs (modality, depth source, encoding, and for
    stage 3 the raw SCADC inputs and depth target)."""
    if cfg.model.arch == "scadc_ssma":
        j = cfg.joint
        return {"modality": "rgb", "depth_source": "", "encoding": cfg.depth,
                "raw_maps": {"stereo": f"depth/{j.stereo}", "lidar": f"depth/{j.lidar}",
                             "sparse": "velodyne_raw", "depth_gt": j.depth_target},
                "optional_maps": ("depth_gt",)}
    return {"modality": cfg.modality, "depth_source": cfg.data.depth_source, "encoding": cfg.depth}


def read_checkpoint(path: str | Path) -> tuple[dict[str, Any], SegConfig]:
    """``(checkpoint dict, its SegConfig)`` of a ``train-seg`` checkpoint (``weights_only`` loading).

    Raises:
        DepthsegError: unreadable file, no ``model``/``config`` entry, or a config that is not a segmentation one.
    """
    path = Path(path)
    if not path.is_file():
        raise DepthsegError(f"{path}: checkpoint not found")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 (any unpickling failure is a bad file to the user)
        raise DepthsegError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ckpt, dict) or "model" not in ckpt or "config" not in ckpt:
        raise DepthsegError(f"{path}: not a depthseg training checkpoint (needs 'model' and 'config' entries)")
    try:
        cfg = config_from_dict(SegConfig, checkpoint_config(ckpt["config"]))
    except ConfigError as e:
        raise DepthsegError(f"{path}: not a segmentation checkpoint (its config: {e})") from None
    return ckpt, cfg


@dataclasses.dataclass(frozen=True)
class Segmenter:
    """A trained segmentation model with the config it was trained with.

    Attributes:
        model: the network in eval mode. config: its :class:`SegConfig`. step: training steps. path: the file.
    """

    model: nn.Module
    config: SegConfig
    step: int
    path: Path

    @property
    def modality(self) -> str:
        """``rgb``, ``depth`` or ``rgbd`` (stage 3: rgbd, the depth from SCADC inside the model; an SSMA of two
        RGB branches: rgb)."""
        return self.config.modality

    @property
    def depth_source(self) -> str:
        """The depth source folder it was trained on (empty for RGB models and for stage 3, whose SCADC reads
        ``joint.stereo`` and ``joint.lidar``)."""
        return self.config.data.depth_source if self.config.model.arch != "scadc_ssma" and self.modality != "rgb" \
            else ""

    @property
    def encoding(self) -> DepthEncoding:
        """The depth encoding its input needs."""
        return self.config.depth

    def __call__(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """``[B, C, H, W]`` logits of a batch of samples (keys as :class:`SegmentationDataset`'s)."""
        return forward(self.model, self.config, batch)["out"]

    def dataset(self, root: str | Path, split: str = "val", depth_source: str | None = None) -> SegmentationDataset:
        """The frames of ``root``'s ``split`` as this model's inputs: full size, no augmentation (``depth_source``
        replaces the trained one, e.g. to feed SCADC depth to a model trained on it)."""
        options = dataset_options(self.config)
        if depth_source and options["depth_source"]:
            options["depth_source"] = depth_source
        return SegmentationDataset(root, split, augment=dataclasses.replace(AugmentConfig(), resize=1.0,
                                                                            val_size=(0, 0)), train=False, **options)


class SameInput(nn.Module):
    """A two-input model fed one input in both places: ``SameInput(ssma)(rgb) == ssma(rgb, rgb)``, an SSMA with
    ``fusion.second_input: rgb`` as a one-input model for the predictors (the wrapped model keeps its keys)."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.model(x, x)


def build_from_config(config: Mapping[str, Any]) -> nn.Module:
    """The untrained model of a checkpoint's ``config`` dict (ImageNet weights not fetched: the checkpoint holds
    the weights): the ``build(config)`` hook of ``depthseg.export``'s spec functions.

    Raises:
        DepthsegError: a config that is not a segmentation config (naming the key).
    """
    try:
        cfg = config_from_dict(SegConfig, checkpoint_config(config))
    except ConfigError as e:
        raise DepthsegError(f"not a segmentation config ({e})") from None
    return build_model(dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, weights="none")))


def model_from_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> Segmenter:
    """Rebuild a trained segmentation model from a ``train-seg`` checkpoint (``best.pt``, ``last.pt``, ...).

    The model is built from the checkpoint's config (ImageNet weights are not fetched: the checkpoint holds
    every weight), loaded with ``strict=True`` and put in eval mode on ``device``.

    Raises:
        DepthsegError: see :func:`read_checkpoint`; weights that do not fit the config's model.
    """
    ckpt, cfg = read_checkpoint(path)
    model = build_model(dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, weights="none")))
    try:
        model.load_state_dict(ckpt["model"], strict=True)
    except RuntimeError as e:
        raise DepthsegError(f"{path}: weights do not fit the {cfg.model.arch} of its config "
                            f"({str(e).splitlines()[0]})") from None
    return Segmenter(model=model.to(device).eval(), config=cfg, step=int(ckpt.get("step", 0)), path=Path(path))
