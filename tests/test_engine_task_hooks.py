"""Task hooks: SSMA-style parameter groups and frozen BatchNorm; a misspelt hook, a missing total, group rates."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch import nn

from depthseg.engine import checkpoint as ckpt
from depthseg.engine.logs import read_scalars
from depthseg.engine.toy import ToyTask
from depthseg.engine.trainer import fit
from depthseg.errors import DepthsegError

from .engine_helpers import toy_config


class FrozenFirstLayer(ToyTask):
    """The first Linear+BN is a "pre-trained expert": 10x smaller rate, BatchNorm kept in eval mode."""

    def param_groups(self, model: nn.Module) -> list[dict]:
        expert = list(model[0].parameters()) + list(model[1].parameters())
        rest = [p for p in model.parameters() if all(p is not q for q in expert)]
        return [{"params": rest}, {"params": expert, "lr_scale": 0.1}]

    def on_train_mode(self, model: nn.Module) -> None:
        model[1].eval()


def test_param_groups_and_train_mode_hook(tmp_path: Path) -> None:
    cfg = toy_config(tmp_path, steps=5, schedule="constant", lr=0.05, val_every=0)
    task = FrozenFirstLayer(cfg.toy)
    torch.manual_seed(0)
    result = fit(task, cfg, log=lambda m: None)
    state = ckpt.load_checkpoint(result.checkpoint)
    assert [g["lr"] for g in state["optimizer"]["param_groups"]] == pytest.approx([0.05, 0.005])
    bn = result.model[1]
    assert torch.equal(bn.running_mean, torch.zeros(8)) and int(bn.num_batches_tracked) == 0  # stats frozen
    plain = fit(ToyTask(cfg.toy), toy_config(tmp_path / "plain", steps=5, val_every=0), log=lambda m: None)
    assert int(plain.model[1].num_batches_tracked) == 5  # without the hook BatchNorm does track


class Misspelt(ToyTask):
    def val_datset(self):  # a typo: the engine would skip it without a word
        return self.val_dataset()


class HalfValidation:
    def build_model(self):
        return nn.Linear(1, 1)

    def train_dataset(self):
        return []

    def training_step(self, model, batch):
        return {}

    def val_dataset(self):
        return []


class WithHelpers(ToyTask):
    """Private helpers, attributes and modules are no hooks."""

    LIMIT = 3

    def __init__(self, cfg) -> None:
        super().__init__(cfg)
        self.loss = nn.MSELoss()  # a callable module attribute

    def _helper(self) -> int:
        return self.LIMIT


@pytest.mark.parametrize(("cls", "message"), [
    (Misspelt, "task Misspelt: 'val_datset' is not a task hook (name helper methods with a leading underscore; "
               "valid hooks: build_model, train_dataset, training_step, collate_fn, param_groups, on_train_mode, "
               "init_sources, val_dataset, val_metrics, validation_step)"),
    (HalfValidation, "task HalfValidation: validation needs val_dataset, val_metrics, validation_step; val_metrics, "
                     "validation_step missing"),
])
def test_a_public_method_that_is_no_hook_fails_at_start(tmp_path: Path, cls, message: str) -> None:
    cfg = toy_config(tmp_path / "run", steps=2)
    task = cls(cfg.toy) if issubclass(cls, ToyTask) else cls()
    with pytest.raises(DepthsegError) as e:
        fit(task, cfg, log=lambda m: None)
    assert str(e.value).startswith(message), str(e.value)
    assert not (tmp_path / "run").exists()  # refused before anything ran or was written


def test_a_task_with_helpers_and_a_hook_set_on_the_instance(tmp_path: Path) -> None:
    cfg = toy_config(tmp_path, steps=2)
    task = WithHelpers(cfg.toy)
    task.on_train_mode = lambda model: None  # an instance attribute counts as the hook
    assert fit(task, cfg, log=lambda m: None).status == "completed"
    task.on_train_mod = lambda model: None
    with pytest.raises(DepthsegError, match="'on_train_mod' is not a task hook"):
        fit(task, toy_config(tmp_path / "b", steps=2), log=lambda m: None)


class NoTotal(ToyTask):
    def training_step(self, model, batch):
        return {"loss": super().training_step(model, batch)["total"]}


def test_a_missing_total_names_the_task(tmp_path: Path) -> None:
    cfg = toy_config(tmp_path, steps=2)
    with pytest.raises(DepthsegError, match="task NoTotal: training_step returned keys 'loss'; it must return a "
                                            "dict with the loss to minimise under 'total'"):
        fit(NoTotal(cfg.toy), cfg, log=lambda m: None)


class NamedGroups(FrozenFirstLayer):
    def param_groups(self, model: nn.Module) -> list[dict]:
        rest, expert = super().param_groups(model)
        return [rest, {**expert, "name": "expert"}]


def test_every_groups_rate_is_logged(tmp_path: Path) -> None:
    cfg = toy_config(tmp_path, steps=3, schedule="constant", lr=0.05)
    fit(NamedGroups(cfg.toy), cfg, log=lambda m: None)
    rows = read_scalars(tmp_path / "scalars.csv")
    last = {n: v for s, n, v in rows if s == 3}
    assert (last["lr/group0"], last["lr/expert"], last["train/lr"]) == pytest.approx((0.05, 0.005, 0.05))
