"""Loop details: epochs and epoch-based step decay, AMP and SyncBN requests on CPU, signals, batch moving."""

from __future__ import annotations

import collections
import dataclasses
import os
import signal
from pathlib import Path

import pytest
import torch

from depthseg.engine.logs import read_scalars
from depthseg.engine.signals import StopRequest
from depthseg.engine.toy import ToyTask
from depthseg.engine.trainer import fit, to_device
from depthseg.errors import DepthsegError

from .engine_helpers import toy_config


def test_epochs_and_step_decay_every_epoch(tmp_path: Path) -> None:
    # 64 samples, batch 16: 4 steps an epoch; x0.5 after every epoch
    cfg = toy_config(tmp_path, steps=0, epochs=3, schedule="step", step_gamma=0.5, step_every_epochs=1, lr=0.04)
    messages: list[str] = []
    result = fit(ToyTask(cfg.toy), cfg, log=messages.append)
    assert (result.step, result.epoch) == (12, 3)
    lrs = [v for s, n, v in read_scalars(tmp_path / "scalars.csv") if n == "train/lr"]
    assert lrs == pytest.approx([0.04] * 4 + [0.02] * 4 + [0.01] * 4)
    assert any("12 steps (4 a epoch)" in m for m in messages)


def test_amp_is_off_on_cpu_with_a_message(tmp_path: Path) -> None:
    cfg = toy_config(tmp_path, steps=2, amp="bf16")
    messages: list[str] = []
    fit(ToyTask(cfg.toy), cfg, log=messages.append)
    assert any("train.amp=bf16 needs CUDA; disabled on cpu" in m for m in messages)


def test_dataset_smaller_than_a_batch_is_an_error(tmp_path: Path) -> None:
    cfg = toy_config(tmp_path, steps=2, batch_size=100)
    with pytest.raises(DepthsegError, match=r"smaller than one global batch \(100\)"):
        fit(ToyTask(cfg.toy), cfg, log=lambda m: None)


def test_stop_request_handles_signals() -> None:
    before = signal.getsignal(signal.SIGTERM)
    with StopRequest() as stop:
        assert not stop.requested
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.signum == signal.SIGTERM  # recorded, not fatal
        stop.signum = None
        os.kill(os.getpid(), signal.SIGINT)
        assert stop.signum == signal.SIGINT
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)  # a second Ctrl-C does not wait for the checkpoint
    assert signal.getsignal(signal.SIGTERM) is before


def test_to_device_walks_batch_records() -> None:
    Pair = collections.namedtuple("Pair", "a b")

    @dataclasses.dataclass
    class Batch:
        rgb: torch.Tensor
        meta: dict

    batch = {"p": Pair(torch.zeros(1), [torch.ones(1)]), "r": Batch(torch.zeros(2), {"k": torch.ones(1)}), "n": 3}
    moved = to_device(batch, torch.device("meta"))
    assert isinstance(moved["p"], Pair) and moved["p"].a.is_meta and moved["p"].b[0].is_meta
    assert isinstance(moved["r"], Batch) and moved["r"].rgb.is_meta and moved["r"].meta["k"].is_meta
    assert moved["n"] == 3


class Counted(torch.Tensor):
    """A tensor that counts the reads that copy it to the host (a device sync on CUDA)."""

    reads = 0
    READS = {torch.Tensor.item, torch.Tensor.tolist, torch.Tensor.__float__, torch.Tensor.__bool__,
             torch.Tensor.__int__, torch.Tensor.numpy, torch.Tensor.cpu}

    @classmethod
    def __torch_function__(cls, func, types, args=(), kwargs=None):
        if func in cls.READS:
            Counted.reads += 1
        return super().__torch_function__(func, types, args, kwargs or {})


class Probe(ToyTask):
    def training_step(self, model, batch):
        terms = super().training_step(model, batch)
        return {**terms, "probe": terms["mse"].as_subclass(Counted)}


def test_loss_terms_are_read_back_only_at_log_every(tmp_path: Path) -> None:
    cfg = toy_config(tmp_path, steps=8, log_every=4)
    Counted.reads = 0
    fit(Probe(cfg.toy), cfg, log=lambda m: None)
    assert Counted.reads == 2  # one read per log row, not one per step
    rows = read_scalars(tmp_path / "scalars.csv")
    probe = [(s, v) for s, n, v in rows if n == "train/probe"]
    mse = [(s, v) for s, n, v in rows if n == "train/mse"]
    assert [s for s, _ in probe] == [4, 8] and [v for _, v in probe] == pytest.approx([v for _, v in mse])
