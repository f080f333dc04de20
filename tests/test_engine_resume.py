"""Exact resumption on CPU: 2k steps in one go equal k steps plus k resumed steps, bit for bit."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from depthseg.engine import checkpoint as ckpt
from depthseg.engine.logs import read_run_json, read_scalars
from depthseg.engine.sampling import ResumableSampler
from depthseg.engine.schedules import lr_factor
from depthseg.engine.toy import ToyTask
from depthseg.engine.trainer import fit
from depthseg.errors import DepthsegError

from .engine_helpers import assert_identical, time_limit, toy_config

# 64 samples, global batch 16: 4 steps an epoch, so k = 6 stops in the middle of the second epoch.
K = 6
# dropout and input jitter make the result depend on the torch RNG and on per-sample augmentation seeds
TOY = {"dropout": 0.2, "jitter": 0.1}


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def run(cfg, resume=None, stop_after=None):
    return fit(ToyTask(cfg.toy), cfg, resume=resume, stop_after=stop_after, log=lambda m: None)


def test_pause_and_resume_is_bit_identical_poly(tmp_path: Path) -> None:
    full = run(toy_config(tmp_path / "full", TOY, steps=2 * K, schedule="poly", checkpoint_every=4))
    cfg = toy_config(tmp_path / "split", TOY, steps=2 * K, schedule="poly", checkpoint_every=4, workers=2)
    first = run(cfg, stop_after=K)
    assert (first.status, first.step, first.epoch) == ("paused", K, 1) and first.exit_code == 3
    state = ckpt.load_checkpoint(first.checkpoint)
    assert (state["step"], state["epoch"], state["sample_in_epoch"]) == (K, 1, 2 * 16)
    half = {k: v.clone() for k, v in first.model.state_dict().items()}
    second = run(cfg, resume="auto")
    assert (second.status, second.step) == ("completed", 2 * K)
    # workers=2 in the split run, 0 in the full one: per-sample seeding makes the loader's workers irrelevant
    assert_identical(full.model.state_dict(), second.model.state_dict())
    assert not torch.equal(half["4.weight"], second.model.state_dict()["4.weight"])  # resumed steps did train
    assert read_run_json(tmp_path / "split")["resumed_from"].endswith(f"step_{K:08d}.pt")
    # the scalar log holds each step once, and the logged rates follow the poly schedule
    rows = read_scalars(tmp_path / "split" / "scalars.csv")
    lrs = {s: v for s, n, v in rows if n == "train/lr"}
    assert sorted(lrs) == list(range(1, 2 * K + 1))
    assert [lrs[s] for s in sorted(lrs)] == pytest.approx([0.05 * lr_factor(s - 1, schedule="poly",
                                                          total_steps=2 * K) for s in sorted(lrs)], rel=1e-12)
    full_rows = read_scalars(tmp_path / "full" / "scalars.csv")
    strip = lambda rs: [(s, n, v) for s, n, v in rs if n != "train/steps_per_s"]  # noqa: E731 (timing differs)
    assert strip(rows) == strip(full_rows)


def test_run_of_k_steps_extended_by_k_is_bit_identical(tmp_path: Path) -> None:
    full = run(toy_config(tmp_path / "full", TOY, steps=2 * K, schedule="constant", optimizer="adamw"))
    first = run(toy_config(tmp_path / "split", TOY, steps=K, schedule="constant", optimizer="adamw"))
    assert first.status == "completed"
    messages: list[str] = []
    cfg_2k = toy_config(tmp_path / "split", TOY, steps=2 * K, schedule="constant", optimizer="adamw")
    second = fit(ToyTask(cfg_2k.toy), cfg_2k, resume=first.checkpoint, log=messages.append)
    assert any(f"config differs from the checkpoint's: train.steps: {K} -> {2 * K}" in m for m in messages)
    assert_identical(full.model.state_dict(), second.model.state_dict())
    other_seed = run(toy_config(tmp_path / "seed1", TOY, steps=2 * K, schedule="constant", optimizer="adamw",
                                seed=1))
    assert not torch.equal(other_seed.model.state_dict()["0.weight"], full.model.state_dict()["0.weight"])


def test_existing_run_needs_resume(tmp_path: Path) -> None:
    cfg = toy_config(tmp_path, steps=2)
    run(cfg)
    with pytest.raises(DepthsegError, match="already holds checkpoints: pass --resume auto"):
        run(cfg)
    assert run(cfg, resume="auto").step == 2  # already complete: nothing more to do


class RecordingToy(ToyTask):
    """The toy task noting the training-set indices of every batch (inputs without jitter identify a sample)."""

    def __init__(self, cfg) -> None:
        super().__init__(cfg)
        self.x = self.train_dataset().x
        self.batches: list[list[int]] = []

    def training_step(self, model, batch):
        rows = batch["x"]
        self.batches.append([int((self.x == r).all(1).nonzero()) for r in rows])
        return super().training_step(model, batch)


def epoch_order(epoch: int, seed: int = 0, n: int = 64) -> list[int]:
    """The order of an epoch as DistributedSampler defines it (seed + epoch)."""
    return torch.randperm(n, generator=torch.Generator().manual_seed(seed + epoch)).tolist()


@pytest.mark.parametrize(("paused_at", "mode", "expected", "end"), [
    # after 1 step of 16: epoch 0 goes on at its sample 16 in batches of 32; the 16 left after that are dropped
    (1, "steps", [(0, 16, 48), (1, 0, 32), (1, 32, 64)], (4, 2, 0)),
    # after 3 steps of 16 only 16 samples are left, fewer than a batch of 32: epoch 1 begins (the reviewer's case)
    (3, "steps", [(1, 0, 32), (1, 32, 64), (2, 0, 32)], (6, 2, 32)),
    # counted in epochs (train.steps=0, 2 epochs): the run still ends with epoch 2, after 3 + 2 steps
    (3, "epochs", [(1, 0, 32), (1, 32, 64)], (5, 2, 0)),
])
def test_resume_with_another_batch_size_continues_at_the_sample(tmp_path: Path, paused_at, mode, expected,
                                                                end) -> None:
    toy = {"jitter": 0.0}
    steps = (20, paused_at + len(expected)) if mode == "steps" else (0, 0)  # (first run, resumed run)
    first = run(toy_config(tmp_path, toy, steps=steps[0], epochs=2, batch_size=16), stop_after=paused_at)
    assert (first.status, first.step) == ("paused", paused_at)
    cfg = toy_config(tmp_path, toy, steps=steps[1], epochs=2, batch_size=32)
    task, messages = RecordingToy(cfg.toy), []
    with time_limit(30):
        result = fit(task, cfg, resume="auto", log=messages.append)
    assert any("train.batch_size 16 -> 32" in m for m in messages), messages
    assert task.batches == [epoch_order(e)[a:b] for e, a, b in expected]
    assert (result.status, result.step, result.epoch) == ("completed", *end[:2])
    state = ckpt.load_checkpoint(result.checkpoint)
    assert (state["step"], state["epoch"], state["sample_in_epoch"]) == end


def test_an_epoch_without_a_batch_is_an_error_not_a_loop(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(ResumableSampler, "__iter__", lambda self: iter([]))  # e.g. a dataset that shrank
    cfg = toy_config(tmp_path, steps=4)
    with time_limit(30), pytest.raises(DepthsegError, match="epoch 0 yielded no batch from sample 0 of 64"):
        run(cfg)


class TwoGroups(ToyTask):
    """An SSMA-like split: the first layer trains at a tenth of the rate, without weight decay."""

    def param_groups(self, model):
        first = list(model[0].parameters())
        rest = [p for p in model.parameters() if all(p is not q for q in first)]
        return [{"params": rest, "name": "head"}, {"params": first, "lr_scale": 0.1, "weight_decay": 0.0}]


@pytest.mark.parametrize("optimizer", ["sgd", "adam"])
def test_resume_applies_changed_optimiser_settings(tmp_path: Path, optimizer: str) -> None:
    old = dict(lr=0.05, momentum=0.9, weight_decay=1e-4, betas=(0.9, 0.999), eps=1e-8)
    new = dict(lr=0.001, momentum=0.5, weight_decay=1e-2, betas=(0.8, 0.99), eps=1e-6)
    cfg = toy_config(tmp_path, steps=8, schedule="poly", optimizer=optimizer, **old)
    first = fit(TwoGroups(cfg.toy), cfg, stop_after=4, log=lambda m: None)
    assert first.status == "paused"
    messages: list[str] = []
    cfg = toy_config(tmp_path, steps=8, schedule="poly", optimizer=optimizer, **new)
    result = fit(TwoGroups(cfg.toy), cfg, resume="auto", log=messages.append)
    line, = [m for m in messages if m.startswith("resume: optimiser settings come from the config")]
    assert "lr 0.05 -> 0.001 (head)" in line and "lr 0.005 -> 0.0001 (group1)" in line, line
    assert "weight_decay 0.0001 -> 0.01 (head)" in line, line  # group1 keeps its own 0.0
    if optimizer == "sgd":
        assert "momentum 0.9 -> 0.5" in line and "betas" not in line, line
    else:
        assert "betas (0.9, 0.999) -> (0.8, 0.99)" in line and "eps 1e-08 -> 1e-06" in line, line
    state = ckpt.load_checkpoint(result.checkpoint)
    groups = state["optimizer"]["param_groups"]
    assert [g["initial_lr"] for g in groups] == pytest.approx([0.001, 0.0001])
    assert state["scheduler"]["base_lrs"] == pytest.approx([0.001, 0.0001])
    assert [g["weight_decay"] for g in groups] == [0.01, 0.0]
    if optimizer == "sgd":
        assert [g["momentum"] for g in groups] == [0.5, 0.5]
    else:
        assert [tuple(g["betas"]) for g in groups] == [(0.8, 0.99)] * 2 and [g["eps"] for g in groups] == [1e-6] * 2
    # the rates trained with after the resume: the new base rate times the poly factor of each step
    rows = read_scalars(tmp_path / "scalars.csv")
    for name, base in (("lr/head", 0.001), ("lr/group1", 0.0001)):
        lrs = {s: v for s, n, v in rows if n == name}
        assert [lrs[s] for s in (5, 6, 7, 8)] == pytest.approx(
            [base * lr_factor(s - 1, schedule="poly", total_steps=8) for s in (5, 6, 7, 8)], rel=1e-9)


def test_resume_refuses_another_optimiser(tmp_path: Path) -> None:
    run(toy_config(tmp_path, steps=4, optimizer="sgd"), stop_after=2)
    with pytest.raises(DepthsegError, match="train.optimizer sgd -> adam: a resume cannot continue another "
                                            "optimiser's state"):
        run(toy_config(tmp_path, steps=4, optimizer="adam"), resume="auto")


def test_validation_and_best_checkpoint_keep_resumption_exact(tmp_path: Path) -> None:
    # validations (at steps 3, 6, 9, 12) draw no random numbers from the training's streams, and a resume carries
    # the best value on: the split run ends with the full run's weights, logs and best.pt
    kw = dict(steps=2 * K, schedule="poly", val_every=3, monitor="val/rmse", monitor_mode="min")
    full = run(toy_config(tmp_path / "full", TOY, **kw))
    cfg = toy_config(tmp_path / "split", TOY, **kw)
    assert run(cfg, stop_after=K - 1).status == "paused"  # stops at step 5, between two validations
    second = run(cfg, resume="auto")
    assert_identical(full.model.state_dict(), second.model.state_dict())
    strip = lambda rs: [(s, n, v) for s, n, v in rs if n != "train/steps_per_s"]  # noqa: E731
    assert strip(read_scalars(tmp_path / "split" / "scalars.csv")) == strip(read_scalars(tmp_path / "full" /
                                                                                          "scalars.csv"))
    best_full, best_split = (ckpt.load_checkpoint(r.best) for r in (full, second))
    assert (best_full["step"], best_full["value"]) == (best_split["step"], best_split["value"])
    assert_identical(best_full["model"], best_split["model"])
