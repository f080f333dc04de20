"""``train-seg`` checkpoints: the one loader of a trained segmenter (evaluation, prediction, export).

:func:`read_checkpoint` reads a checkpoint and its :class:`~depthseg.segmentation.config.SegConfig` (also for the
checks of the checkpoints that start a run); :func:`load_segmenter` rebuilds the network its config describes
(:mod:`~depthseg.segmentation.architectures`), loads its weights strictly and returns a :class:`Segmenter`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch
from torch import nn

from depthseg.encodings import DepthEncoding
from depthseg.engine.checkpoint import load_weights_only
from depthseg.engine.config import ConfigError, config_from_dict
from depthseg.errors import DepthsegError
from depthseg.segmentation.architectures import Architecture, architecture
from depthseg.segmentation.config import SegConfig, checkpoint_config
from depthseg.segmentation.dataset import SegmentationDataset
from depthseg.segmentation.transforms import AugmentConfig


def read_checkpoint(path: str | Path) -> tuple[dict[str, Any], SegConfig]:
    """``(checkpoint dict, its SegConfig)`` of a ``train-seg`` checkpoint (``weights_only`` loading).

    Raises:
        DepthsegError: unreadable file, no ``model``/``config`` entry, or a config that is not a segmentation one.
    """
    path = Path(path)
    if not path.is_file():
        raise DepthsegError(f"{path}: checkpoint not found")
    ckpt = load_weights_only(path)
    if not isinstance(ckpt, dict) or "model" not in ckpt or "config" not in ckpt:
        raise DepthsegError(f"{path}: not a depthseg training checkpoint (needs 'model' and 'config' entries)")
    try:
        cfg = config_from_dict(SegConfig, checkpoint_config(ckpt["config"]))
    except ConfigError as e:
        raise DepthsegError(f"{path}: not a segmentation checkpoint (its config: {e})") from None
    return ckpt, cfg


@dataclasses.dataclass(frozen=True)
class Segmenter:
    """A trained segmentation network with the config it was trained with.

    Attributes:
        model: the network in eval mode. config: its :class:`SegConfig`. step: training steps. path: the file.
    """

    model: nn.Module
    config: SegConfig
    step: int
    path: Path

    @property
    def architecture(self) -> Architecture:
        return architecture(self.config)

    @property
    def inputs(self) -> tuple[str, ...]:
        """The batch keys the network reads, in the order of its arguments (:meth:`Architecture.inputs`)."""
        return self.architecture.inputs(self.config)

    @property
    def modality(self) -> str:
        """``rgb``, ``depth`` or ``rgbd`` (stage 3: rgbd, the depth from SCADC inside the model; an SSMA of two
        RGB branches: rgb)."""
        return self.config.modality

    @property
    def depth_source(self) -> str:
        """The depth source folder its ``depth`` input was trained on (empty for a model that reads none, e.g. an
        RGB model, or stage 3, whose SCADC reads ``joint.stereo`` and ``joint.lidar``)."""
        return self.architecture.depth_source(self.config)

    @property
    def encoding(self) -> DepthEncoding:
        """The depth encoding its input needs."""
        return self.config.depth

    def __call__(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """``[B, C, H, W]`` logits of a batch of samples (keys as :class:`SegmentationDataset`'s)."""
        return self.architecture.forward(self.model, self.config, batch)["out"]

    def dataset(self, root: str | Path, split: str = "val", depth_source: str | None = None) -> SegmentationDataset:
        """The frames of ``root``'s ``split`` as this model's inputs: full size, no augmentation (``depth_source``
        replaces the trained one, e.g. to feed SCADC depth to a model trained on it)."""
        options = self.architecture.dataset_options(self.config)
        if depth_source and options["depth_source"]:
            options["depth_source"] = depth_source
        return SegmentationDataset(root, split, augment=dataclasses.replace(AugmentConfig(), resize=1.0,
                                                                            val_size=(0, 0)), train=False, **options)


def _weights_do_not_fit(path: Path, cfg: SegConfig, detail: str) -> DepthsegError:
    return DepthsegError(f"{path}: its weights do not fit the {architecture(cfg).title} of its config ({detail})")


def load_segmenter(path: str | Path, device: str | torch.device = "cpu") -> Segmenter:
    """Rebuild a trained segmenter from a ``train-seg`` checkpoint (``best.pt``, ``last.pt``, ...).

    The network is built from the checkpoint's config (ImageNet weights are not fetched: the checkpoint holds
    every weight), loaded with every key and shape checked and put in eval mode on ``device``.

    Raises:
        DepthsegError: see :func:`read_checkpoint`; weights that do not fit the config's network (naming the first
            missing, unexpected or misshapen key).
    """
    path = Path(path)
    ckpt, cfg = read_checkpoint(path)
    model = architecture(cfg).build(cfg, backbone_weights=False)
    state = ckpt["model"]
    if not isinstance(state, dict):
        raise DepthsegError(f"{path}: its 'model' entry is a {type(state).__name__}, not a state dict")
    try:
        result = model.load_state_dict(state, strict=False)
    except RuntimeError as e:  # shape mismatches: torch's message runs over many lines
        lines = [ln.strip() for ln in str(e).splitlines() if "size mismatch" in ln]
        raise _weights_do_not_fit(path, cfg, lines[0] if lines else str(e).splitlines()[0]) from None
    if result.missing_keys or result.unexpected_keys:
        parts = []
        if result.missing_keys:
            parts.append(f"{len(result.missing_keys)} missing, e.g. {result.missing_keys[0]}")
        if result.unexpected_keys:
            parts.append(f"{len(result.unexpected_keys)} unexpected, e.g. {result.unexpected_keys[0]}")
        raise _weights_do_not_fit(path, cfg, "; ".join(parts))
    return Segmenter(model=model.to(device).eval(), config=cfg, step=int(ckpt.get("step", 0)), path=path)
