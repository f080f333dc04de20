"""Segmentation models from a config or a checkpoint: the one builder that training, evaluation and export use.

``build_model(cfg)`` maps a :class:`~depthseg.segmentation.config.SegConfig` to the ``ssma`` package's builders;
:func:`model_from_checkpoint` rebuilds a trained model from a ``train-seg`` checkpoint (its ``config`` entry) and
loads its weights strictly.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch
from torch import nn

import ssma
from depthseg.encodings import DepthEncoding
from depthseg.engine.config import ConfigError, config_from_dict
from depthseg.errors import DepthsegError
from depthseg.segmentation.config import SegConfig
from depthseg.segmentation.dataset import SegmentationDataset
from depthseg.segmentation.transforms import AugmentConfig


def build_model(cfg: SegConfig) -> nn.Module:
    """The untrained model of a config: ``ssma.adapnet_pp`` or ``ssma.ssma``."""
    m = cfg.model
    common = dict(num_classes=m.num_classes, backbone=m.backbone, width=m.width,
                  weights="imagenet" if m.weights == "imagenet" else None, rates=m.rates,
                  aspp_rates=tuple(m.aspp_rates), dropout=m.dropout)
    try:
        if m.arch == "ssma":
            return ssma.ssma(depth_channels=cfg.depth.channels, **common)
        return ssma.adapnet_pp(in_channels=3 if m.input == "rgb" else cfg.depth.channels, **common)
    except ssma.WeightsUnavailableError as e:
        raise DepthsegError(f"model.weights=imagenet: {e}") from None


def forward(model: nn.Module, cfg: SegConfig, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Run a model on a batch with the inputs its config says it reads (``rgb``, ``depth`` or both)."""
    modality = cfg.model.modality
    if modality == "rgbd":
        return model(batch["rgb"], batch["depth"])
    return model(batch["rgb"] if modality == "rgb" else batch["depth"])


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
        cfg = config_from_dict(SegConfig, ckpt["config"])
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
        """``rgb``, ``depth`` or ``rgbd``."""
        return self.config.model.modality

    @property
    def depth_source(self) -> str:
        """The depth source folder it was trained on (empty for RGB models)."""
        return self.config.data.depth_source if self.modality != "rgb" else ""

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
        return SegmentationDataset(root, split, modality=self.modality,  # type: ignore[arg-type]
                                   depth_source=(depth_source or self.depth_source), encoding=self.encoding,
                                   augment=dataclasses.replace(AugmentConfig(), resize=1.0, val_size=(0, 0)),
                                   train=False)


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
