"""BatchNorm re-estimation after training (``post.recalibrate_bn`` of a SCADC config).

During training each BatchNorm keeps running statistics with momentum 0.1, so at the end they mix the activations
of many earlier weights; with few, fast-changing steps (the CPU preset) eval-mode outputs then differ from what the
final weights compute in training. This pass recomputes every BatchNorm's statistics as the plain average over the
training frames (leakage rule applied, no augmentation; the batch of the config), with the final weights and no
gradient, and writes ``checkpoints/recalibrated.pt``: ``model`` and ``config`` as in the engine's checkpoints, plus
``step`` and ``recalibrated_on`` (frames). The engine's own checkpoints are left untouched (resume uses them).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from depthseg.completion.data import ScadcDataConfig, ScadcFrames
from depthseg.io.atomic import atomic_write_bytes

RECALIBRATED = "recalibrated.pt"


def _data_config(config: Mapping[str, Any]) -> ScadcDataConfig:
    data = dict(config["data"])
    for key in ("resize", "crop"):
        data[key] = tuple(data[key])
    return ScadcDataConfig(**data)


@torch.no_grad()
def recalibrate_bn(model: nn.Module, dataset: ScadcFrames, batch_size: int) -> int:
    """Replace every BatchNorm's running statistics by their average over ``dataset``; returns the frames used."""
    norms = [m for m in model.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    saved = [m.momentum for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # cumulative average
    model.train()
    try:
        for start in range(0, len(dataset), batch_size):
            batch = torch.utils.data.default_collate(
                [dataset[i] for i in range(start, min(start + batch_size, len(dataset)))])
            model(batch["stereo"], batch["lidar"], batch["sparse"])
    finally:
        for m, momentum in zip(norms, saved):
            m.momentum = momentum
        model.eval()
    return len(dataset)


def recalibrate_checkpoint(checkpoint: str | Path, out: str | Path | None = None) -> Path:
    """Re-estimate the BatchNorm statistics of a train-depth checkpoint; writes ``out`` (default
    ``recalibrated.pt`` beside it) atomically and returns its path."""
    from depthseg.completion.task import load_trained

    checkpoint = Path(checkpoint)
    model, state = load_trained(checkpoint)
    config = state["config"]
    guide_sigma = float(config["model"].get("guide_sigma", 0.6))
    dataset = ScadcFrames(_data_config(config), config["data"]["train_split"], train=False, guide_sigma=guide_sigma,
                          exclude_val_drives=True)
    frames = recalibrate_bn(model, dataset, int(config["train"]["batch_size"]))
    out = Path(out) if out is not None else checkpoint.parent / RECALIBRATED
    record = {"model": model.state_dict(), "config": config, "step": state.get("step", 0), "recalibrated_on": frames}
    atomic_write_bytes(out, lambda f: torch.save(record, f))
    return out
