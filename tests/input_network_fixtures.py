"""The official reference files of PSMNet and SSDC (../shared/{psmnet,ssdc}_official), and checkpoints written in
the layouts the official training scripts write (PSMNet's finetune.py, SSDC's main.py)."""

from __future__ import annotations

import argparse
import os
import sys
import types
from collections import OrderedDict
from pathlib import Path

import pytest
import torch

from .conftest import REPO


def shared_folder(name: str, env: str, marker: str) -> Path | None:
    """``../shared/<name>`` (or ``$<env>``) when it holds ``marker``, else None."""
    for path in [Path(p) for p in filter(None, [os.environ.get(env)])] + [REPO.parent / "shared" / name,
                                                                           REPO.parent.parent / "shared" / name]:
        if (path / marker).is_file():
            return path
    return None


PSMNET_REFS = shared_folder("psmnet_official", "DEPTHSEG_PSMNET_OFFICIAL", "state_dict.pt")
SSDC_REFS = shared_folder("ssdc_official", "DEPTHSEG_SSDC_OFFICIAL", "state_dict.pt")


def need(refs: Path | None, name: str) -> Path:
    """The reference folder, or skip the test saying where it was looked for."""
    if refs is None:
        pytest.skip(f"official {name} reference files not found under {REPO.parent / 'shared'} "
                    f"(set DEPTHSEG_{name.upper()}_OFFICIAL)")
    return refs


def save_psmnet_checkpoint(path: Path, state: dict[str, torch.Tensor], legacy: bool = False) -> Path:
    """What finetune.py writes: ``{'epoch', 'state_dict' (of nn.DataParallel: 'module.' keys), 'train_loss',
    'test_loss'}``; ``legacy``: the pre-1.6 serialization the 2018 releases are in."""
    ckpt = {"epoch": 300, "state_dict": OrderedDict(("module." + k, v) for k, v in state.items()),
            "train_loss": 0.61, "test_loss": 1.83}
    torch.save(ckpt, path, _use_new_zipfile_serialization=not legacy)
    return path


def psmnet_checkpoint(path: Path, variant: str = "stackhourglass") -> Path:
    """A PSMNet checkpoint file in the released layout: the shared reference weights when present, else a
    freshly built network's."""
    if PSMNET_REFS is not None:
        name = "state_dict.pt" if variant == "stackhourglass" else "state_dict_basic.pt"
        sd = torch.load(PSMNET_REFS / name, weights_only=True)["state_dict"]
        return save_psmnet_checkpoint(path, {k.removeprefix("module."): v for k, v in sd.items()})
    from scadc.inputs.psmnet import build_psmnet

    torch.manual_seed(0)
    return save_psmnet_checkpoint(path, build_psmnet(variant).state_dict())


def save_ssdc_checkpoint(path: Path, state: dict[str, torch.Tensor], mode: str, layers: int = 34) -> Path:
    """What SSDC's main.py writes (helper.save_checkpoint): ``{'epoch', 'model', 'best_result' (a
    metrics.Result), 'optimizer' (Adam's state_dict), 'args' (the argparse.Namespace)}``. The ``metrics`` module
    exists only while saving, as on a machine without the official repository."""
    metrics = types.ModuleType("metrics")

    class Result:
        def __init__(self) -> None:
            self.rmse, self.mae, self.irmse = 795.2, 250.1, 2.3

    Result.__module__, Result.__qualname__ = "metrics", "Result"
    metrics.Result = Result
    param = torch.nn.Parameter(torch.zeros(3))
    adam = torch.optim.Adam([param], lr=1e-5)
    param.grad = torch.ones(3)
    adam.step()
    args = argparse.Namespace(input=mode, layers=layers, pretrained=False, train_mode="sparse+photo", lr=1e-5,
                              batch_size=16, use_pose=True, use_rgb=True, use_d=True, use_g="g" in mode, w1=0.1,
                              w2=0.1, data_folder="../data", result="../results", val="select", rank_metric="rmse")
    sys.modules["metrics"] = metrics
    try:
        torch.save({"epoch": 11, "model": OrderedDict(state), "best_result": Result(),
                    "optimizer": adam.state_dict(), "args": args}, path)
    finally:
        del sys.modules["metrics"]
    return path


def ssdc_checkpoint(path: Path, mode: str = "rgbd") -> Path:
    """An SSDC checkpoint file in main.py's layout: for rgbd the shared reference weights when present, else a
    freshly built network's (ResNet-34)."""
    if mode == "rgbd" and SSDC_REFS is not None:
        state = torch.load(SSDC_REFS / "state_dict.pt", weights_only=True)["model"]
    else:
        from scadc.inputs.ssdc import DepthCompletionNet

        torch.manual_seed(0)
        state = DepthCompletionNet(mode).state_dict()
    return save_ssdc_checkpoint(path, state, mode)


def assert_one_line_checkpoint_error(load, path, *needles) -> str:
    """``load(path)`` raises a :class:`scadc.inputs.checkpoints.CheckpointError` of one line that names ``path`` and
    holds every needle; returns its message."""
    from scadc.inputs.checkpoints import CheckpointError

    with pytest.raises(CheckpointError) as e:
        load(path)
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg, msg
    for n in needles:
        assert n in msg, msg
    return msg
