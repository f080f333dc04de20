"""Test-time views: a segmenter's softmax averaged over scales and horizontal flips, at the label's size.

SSMA's and AdapNet++'s papers report multi-scale + flip inference beside the single-scale figures; ``evaluate-seg``
and ``predict`` take ``--scales 0.5,0.75,1,1.25,1.5 --flip`` (:class:`Views`). This file knows nothing of
checkpoints or datasets: it reaches the segmenter through two callables.

* ``logits_of(inputs)``, the logits of a batch: the network's inputs by name, ``[B, C_i, h, w]`` (one size for
  all) -> ``[B, K, h, w]`` logits at that size (:meth:`depthseg.segmentation.inference.FramePredictor.logits`:
  padding to the stride, the network's forward, the crop back).
* each :class:`Frame`'s ``inputs_at(size)``: its network inputs by name, ``[C_i, h, w]`` at network size
  ``(h, w)``, built by the predictor (:mod:`depthseg.segmentation.inference`): the image resized bilinearly; the
  depth encoding recomputed from the metric depth resized with nearest resampling and K scaled alike (HHA's
  normals, heights and angles are those of the map the network sees, as in training); SCADC's maps resized with
  nearest resampling.

For each scale ``s`` the network sees ``round(H * resize * s) x round(W * resize * s)`` (``resize``: the training
scale, ``augment.resize``); with ``flip`` the mirrored inputs join the same batch (a mirrored HHA image is the HHA
image of the mirrored scene: disparity, height and the angle to gravity do not change under a left-right mirror).
Each view's logits are mirrored back, resized bilinearly to the label's size and turned into probabilities; their
mean is the prediction's score (argmax). The two views of a scale are summed first, so the average is exactly
mirror-symmetric where the views are. One view (scales ``1``, no flip) takes the argmax of the logits at the label's
size: the prediction of the single-scale path, bit for bit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import torch
from torch.nn import functional as nnf

from depthseg.errors import DepthsegError

#: ``{name: [B, C_i, h, w]} -> logits [B, K, h, w]``
LogitsFn = Callable[[Mapping[str, torch.Tensor]], torch.Tensor]


@dataclasses.dataclass(frozen=True)
class Views:
    """The test-time views: ``scales`` (factors of the training scale) and ``flip`` (add each one mirrored)."""

    scales: tuple[float, ...] = (1.0,)
    flip: bool = False

    def __post_init__(self) -> None:
        if not self.scales or any(not s > 0 for s in self.scales) or len(set(self.scales)) != len(self.scales):
            raise ValueError(f"scales must be distinct and > 0, got {list(self.scales)}")

    @property
    def single(self) -> bool:
        """One view: the single-scale prediction."""
        return self.scales == (1.0,) and not self.flip

    def record(self) -> dict:
        """What ``metrics.json`` and ``predict.json`` record: ``{"scales": [...], "flip": bool}``."""
        return {"scales": list(self.scales), "flip": self.flip}


def parse_scales(text: str) -> tuple[float, ...]:
    """``"0.5,0.75,1"`` -> ``(0.5, 0.75, 1.0)``.

    Raises:
        DepthsegError: not a comma-separated list of distinct numbers > 0 (one line naming ``--scales``).
    """
    try:
        scales = tuple(float(v) for v in text.split(","))
        Views(scales)
    except ValueError:
        raise DepthsegError(f"--scales {text}: expected distinct numbers > 0 separated by commas, e.g. "
                            f"0.5,0.75,1,1.25,1.5") from None
    return scales


@dataclasses.dataclass(frozen=True)
class Frame:
    """One frame to segment.

    Attributes:
        inputs_at: ``(h, w) -> {name: [C_i, h, w] float32}``, the network's inputs by name (e.g. ``rgb``, ``depth``).
        size: ``(H, W)`` of the image (the scales apply to it).
        target: ``(H, W)`` of the prediction (the label's size).
    """

    inputs_at: Callable[[tuple[int, int]], dict[str, torch.Tensor]]
    size: tuple[int, int]
    target: tuple[int, int]


def network_size(size: tuple[int, int], scale: float) -> tuple[int, int]:
    """``(h, w)`` the network sees for an image of ``size`` at ``scale`` (at least 1 x 1)."""
    return max(1, round(size[0] * scale)), max(1, round(size[1] * scale))


def _at(logits: torch.Tensor, target: tuple[int, int]) -> torch.Tensor:
    """``[K, h, w]`` logits resized (bilinear) to ``target``."""
    if tuple(logits.shape[-2:]) == tuple(target):
        return logits
    return nnf.interpolate(logits[None].float(), size=target, mode="bilinear", align_corners=False)[0]


@torch.no_grad()
def segment(frames: Sequence[Frame], logits_of: LogitsFn, views: Views = Views(), resize: float = 1.0,
            probabilities: bool = False) -> list[np.ndarray] | tuple[list[np.ndarray], list[torch.Tensor]]:
    """Predict ``frames`` together (one batch a scale and network size).

    Args:
        frames: the frames (frames of one network size share a batch; others get their own).
        logits_of: the logits of a batch (see the module doc).
        views: the scales and flip.
        resize: the training scale the views' scales multiply.
        probabilities: also return each frame's mean probabilities ``[K, H, W]`` (the views' softmax; with one
            view its softmax).

    Returns:
        ``[H, W] uint8`` train ids a frame, at its ``target`` size (and the probabilities).
    """
    scores: list[torch.Tensor | None] = [None] * len(frames)
    for s in views.scales:
        sizes = [network_size(f.size, resize * s) for f in frames]
        for size in dict.fromkeys(sizes):
            idx = [i for i, z in enumerate(sizes) if z == size]
            per_frame = [frames[i].inputs_at(size) for i in idx]
            batch = {k: torch.stack([inputs[k] for inputs in per_frame]) for k in per_frame[0]}
            if views.flip:
                batch = {k: torch.cat([t, t.flip(-1)]) for k, t in batch.items()}
            logits = logits_of(batch)
            n = len(idx)
            for j, i in enumerate(idx):
                target = frames[i].target
                if views.single:
                    scores[i] = _at(logits[j], target)
                    continue
                p = torch.softmax(_at(logits[j], target).float(), dim=0)
                if views.flip:
                    p = p + torch.softmax(_at(logits[n + j].flip(-1), target).float(), dim=0)
                scores[i] = p if scores[i] is None else scores[i] + p
    preds = [score.argmax(0).to(torch.uint8).cpu().numpy() for score in scores]
    if not probabilities:
        return preds
    count = len(views.scales) * (2 if views.flip else 1)
    return preds, [torch.softmax(score.float(), 0) if views.single else score / count for score in scores]
