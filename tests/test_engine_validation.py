"""The engine-owned validation loop: shards without padding, torchmetrics values, the best checkpoint."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F  # noqa: N812
from torchmetrics import Metric

from depthseg.engine import checkpoint as ckpt
from depthseg.engine.config import ConfigError
from depthseg.engine.logs import read_run_json, read_scalars
from depthseg.engine.toy import ToyRegression, ToyTask
from depthseg.engine.trainer import fit
from depthseg.engine.validation import ShardSampler, metric_values
from depthseg.errors import DepthsegError

from .engine_helpers import sub_env, toy_config


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def quiet(task, cfg, **kw):
    return fit(task, cfg, log=lambda m: None, **kw)


def test_shards_cover_every_sample_once() -> None:
    assert [list(ShardSampler(5, r, 2)) for r in (0, 1)] == [[0, 2, 4], [1, 3]]
    assert [len(ShardSampler(5, r, 2)) for r in (0, 1)] == [3, 2]
    assert [list(ShardSampler(2, r, 3)) for r in (0, 1, 2)] == [[0], [1], []]


def test_metric_values_names() -> None:
    assert metric_values("rmse", torch.tensor(2.0)) == {"val/rmse": 2.0}
    assert metric_values("depth", {"rmse_mm": torch.tensor(3.0), "mae_mm": 1.5}) == \
        {"val/depth/rmse_mm": 3.0, "val/depth/mae_mm": 1.5}
    assert metric_values("iou", torch.tensor([0.5, 0.25])) == {"val/iou/0": 0.5, "val/iou/1": 0.25}
    with pytest.raises(DepthsegError, match="validation metric 'x': compute\\(\\) gave \\[2, 2\\]"):
        metric_values("x", torch.zeros(2, 2))


class DictMetric(Metric):
    """Mean absolute and maximal error, as a dict (logged as val/err/mae, val/err/max)."""

    def __init__(self) -> None:
        super().__init__()
        self.add_state("abs_sum", torch.tensor(0.0), dist_reduce_fx="sum")
        self.add_state("worst", torch.tensor(0.0), dist_reduce_fx="max")
        self.add_state("n", torch.tensor(0), dist_reduce_fx="sum")

    def update(self, pred: torch.Tensor, target: torch.Tensor) -> None:
        err = (pred - target).abs()
        self.abs_sum += err.sum()
        self.worst = torch.maximum(self.worst, err.max())
        self.n += err.numel()

    def compute(self) -> dict[str, torch.Tensor]:
        return {"mae": self.abs_sum / self.n, "max": self.worst}


class DictToy(ToyTask):
    def val_metrics(self):
        return {**super().val_metrics(), "err": DictMetric()}


def test_validation_values_equal_a_direct_evaluation(tmp_path: Path) -> None:
    cfg = toy_config(tmp_path, {"val_samples": 37}, steps=4, val_every=2, workers=1)  # 37: a last batch of 5
    result = quiet(DictToy(cfg.toy), cfg)
    data = ToyRegression(37, 4, 0.0, cfg.toy.data_seed + 1)
    model = result.model.eval()
    with torch.no_grad():
        pred = model(data.x)
    mse = F.mse_loss(pred, data.y).item()
    assert result.metrics["val/mse"] == pytest.approx(mse, rel=1e-5)
    assert result.metrics["val/rmse"] == pytest.approx(mse ** 0.5, rel=1e-5)
    assert result.metrics["val/err/mae"] == pytest.approx((pred - data.y).abs().mean().item(), rel=1e-5)
    assert result.metrics["val/err/max"] == pytest.approx((pred - data.y).abs().max().item(), rel=1e-5)
    rows = read_scalars(tmp_path / "scalars.csv")
    assert sorted({s for s, n, _ in rows if n == "val/rmse"}) == [2, 4]
    assert read_run_json(tmp_path)["metrics"] == result.metrics


class Scripted(Metric):
    """A metric whose successive computes give scripted values (to test the best-checkpoint rule)."""

    def __init__(self, values: list[float]) -> None:
        super().__init__()
        self.values = values
        self.add_state("dummy", torch.tensor(0.0), dist_reduce_fx="sum")

    def update(self, *args) -> None:
        self.dummy += 1

    def compute(self) -> torch.Tensor:
        return torch.tensor(self.values.pop(0))


class ScriptedToy(ToyTask):
    def __init__(self, cfg, values) -> None:
        super().__init__(cfg)
        self.values = values

    def val_metrics(self):
        return {"score": Scripted(self.values)}


@pytest.mark.parametrize(("mode", "best_step"), [("max", 8), ("min", 4)])
def test_best_checkpoint_follows_the_monitored_value(tmp_path: Path, mode: str, best_step: int) -> None:
    scores = [0.3, 0.5, 0.1, 0.7, 0.7, float("nan")]  # validations at steps 2, 4, ..., 12 (a tie is no better)
    if mode == "min":
        scores = [0.3, 0.2, 0.9, 0.25, 0.5, float("nan")]
    cfg = toy_config(tmp_path, steps=12, val_every=2, monitor="val/score", monitor_mode=mode, checkpoint_every=2,
                     keep_last=10)
    messages: list[str] = []
    result = fit(ScriptedToy(cfg.toy, list(scores)), cfg, log=messages.append)
    best = ckpt.load_checkpoint(result.best)
    assert result.best == tmp_path / "checkpoints" / "best.pt"
    assert best["step"] == best_step and best["monitor"] == "val/score" and best["monitor_mode"] == mode
    assert best["value"] == pytest.approx(scores[best_step // 2 - 1])
    step_state = ckpt.load_checkpoint(tmp_path / "checkpoints" / f"step_{best_step:08d}.pt")
    for k, v in step_state["model"].items():  # best.pt holds the weights of that step
        assert torch.equal(v, best["model"][k]), k
    assert "optimizer" not in best
    info = read_run_json(tmp_path)["best"]
    assert (info["monitor"], info["step"], info["checkpoint"]) == ("val/score", best_step, str(result.best))
    assert any(f"best val/score={scores[best_step // 2 - 1]:.6g}" in m for m in messages)
    with pytest.raises(DepthsegError, match="best.pt: not a resumable checkpoint \\(no optimizer\\)"):
        quiet(ScriptedToy(cfg.toy, [1.0]), cfg, resume=result.best)


def test_best_value_survives_a_resume(tmp_path: Path) -> None:
    cfg = toy_config(tmp_path, steps=8, val_every=2, monitor="val/score", monitor_mode="max")
    first = quiet(ScriptedToy(cfg.toy, [0.2, 0.9]), cfg, stop_after=4)
    assert first.status == "paused" and ckpt.load_checkpoint(first.best)["step"] == 4
    # after the resume every value is worse than 0.9 of step 4: best.pt must stay step 4's
    second = quiet(ScriptedToy(cfg.toy, [0.5, 0.8]), cfg, resume="auto")
    assert second.status == "completed" and ckpt.load_checkpoint(second.best)["step"] == 4
    assert read_run_json(tmp_path)["best"]["step"] == 4


def test_monitor_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="train.monitor: val/rmse needs train.val_every > 0"):
        toy_config(tmp_path, monitor="val/rmse", val_every=0)
    with pytest.raises(ConfigError, match="train.monitor: 'rmse' is not a validation value"):
        toy_config(tmp_path, monitor="rmse", val_every=2)
    cfg = toy_config(tmp_path / "a", steps=4, val_every=2, monitor="val/miou")
    with pytest.raises(DepthsegError, match=r"train.monitor=val/miou: not a validation value \(logged: val/mse, "
                                            r"val/rmse\)"):
        quiet(ToyTask(cfg.toy), cfg)

    class NoVal(ToyTask):
        def val_dataset(self):
            return None

    cfg = toy_config(tmp_path / "b", steps=4, val_every=2, monitor="val/rmse")
    with pytest.raises(DepthsegError, match="train.monitor=val/rmse: task NoVal has no validation set"):
        quiet(NoVal(cfg.toy), cfg)


# 5 validation samples over 2 ranks: a padding sampler (DistributedSampler) would score sample 0 twice
DDP_VALIDATION = textwrap.dedent("""
    import sys
    import torch
    from torchmetrics import MeanMetric
    from depthseg.engine.toy import ToyTask
    from depthseg.engine.trainer import fit
    from tests.engine_helpers import toy_config

    class FiveValues(ToyTask):
        def val_dataset(self):
            return [torch.tensor([v]) for v in (1.0, 2.0, 3.0, 4.0, 100.0)]

        def val_metrics(self):
            return {"mean": MeanMetric()}

        def validation_step(self, model, batch, metrics):
            metrics["mean"].update(batch)

    cfg = toy_config(sys.argv[1], {"norm": "none"}, steps=2, val_every=2, batch_size=4)
    torch.set_num_threads(1)
    result = fit(FiveValues(cfg.toy), cfg, log=lambda m: None)
    # one file a rank: the two ranks' prints could interleave on the shared stdout
    import os
    from pathlib import Path
    Path(sys.argv[1] + f".rank{os.environ['RANK']}").write_text(repr(result.metrics["val/mean"]))
""")


@pytest.mark.slow
def test_distributed_validation_has_no_padding(tmp_path: Path) -> None:
    script = tmp_path / "five.py"
    script.write_text(DDP_VALIDATION)
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                           str(script), str(out)], env=sub_env(), cwd=Path(__file__).resolve().parent.parent,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    means = [Path(f"{out}.rank{r}").read_text() for r in (0, 1)]
    assert means == ["22.0", "22.0"], done.stdout  # (1 + 2 + 3 + 4 + 100) / 5 on both ranks; padded: 111 / 6
    assert read_run_json(out)["metrics"]["val/mean"] == 22.0
