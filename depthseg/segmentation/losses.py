"""The segmentation loss: cross-entropy with ignore index 255 on the output and the auxiliary heads."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
import torch.nn.functional as F  # noqa: N812 (the PyTorch convention)

from depthseg.segmentation.transforms import IGNORE


class SegmentationLoss:
    """``L = CE(out) + w4 CE(aux_4) + w8 CE(aux_8)`` (AdapNet++: 0.6, 0.5), ignore label 255.

    Args:
        aux_weights: weights of ``aux_4`` and ``aux_8`` (used when the model returns them: in training mode).
        class_weights: optional per-class weights (``[num_classes]``).

    Returns (on call): ``{"total", "ce", "aux_4", "aux_8"}`` (the aux terms when present), scalar tensors; only
    ``total`` carries gradients.
    """

    def __init__(self, aux_weights: Sequence[float] = (0.6, 0.5), class_weights: Sequence[float] = ()) -> None:
        self.aux_weights = {"aux_4": float(aux_weights[0]), "aux_8": float(aux_weights[1])}
        self.class_weights = torch.tensor(class_weights, dtype=torch.float32) if len(class_weights) else None

    def _ce(self, logits: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
        weight = self.class_weights.to(logits.device) if self.class_weights is not None else None
        return F.cross_entropy(logits.float(), label, weight=weight, ignore_index=IGNORE)

    def __call__(self, out: Mapping[str, torch.Tensor], label: torch.Tensor) -> dict[str, torch.Tensor]:
        ce = self._ce(out["out"], label)
        terms = {"ce": ce.detach()}
        total = ce
        for key, weight in self.aux_weights.items():
            if key in out:
                aux = self._ce(out[key], label)
                terms[key] = aux.detach()
                total = total + weight * aux
        return {"total": total, **terms}
