"""Stops: a NaN loss names the step and keeps the last good checkpoint; SIGTERM checkpoints and exits 143."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import torch

from depthseg.cli import main
from depthseg.engine import checkpoint as ckpt
from depthseg.engine.logs import read_run_json, read_scalars
from depthseg.engine.toy import ToyTask
from depthseg.engine.trainer import NonFiniteLossError, fit

from .engine_helpers import PYTHON, REPO, assert_identical, model_state, sub_env, time_limit, toy_config


def test_nan_loss_stops_naming_the_step_and_keeps_last_good(tmp_path: Path) -> None:
    cfg = toy_config(tmp_path, {"nan_at_step": 6}, steps=20, checkpoint_every=2, keep_last=3)
    with pytest.raises(NonFiniteLossError, match=r"non-finite loss at step 6 \(total=nan.*last good checkpoint .*"
                                                 r"step_00000004\.pt"):
        fit(ToyTask(cfg.toy), cfg, log=lambda m: None)
    assert [s for s, _ in ckpt.step_checkpoints(tmp_path)] == [2, 4]
    last = ckpt.load_checkpoint(tmp_path / ckpt.CHECKPOINT_DIR / ckpt.LAST_NAME)
    assert last["step"] == 4 and all(torch.isfinite(v).all() for v in last["model"].values() if v.is_floating_point())
    info = read_run_json(tmp_path)
    assert info["status"] == "failed" and "step 6" in info["error"]
    assert max(s for s, _, _ in read_scalars(tmp_path / "scalars.csv")) == 5


def test_nan_loss_through_the_command_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "run"
    code = main(["train-toy", "--config", str(REPO / "configs" / "toy.yaml"), f"train.output_dir={out}",
                 "train.progress=false", "train.device=cpu", "train.steps=10", "toy.nan_at_step=3",
                 "train.val_every=0", "train.monitor=", "train.tensorboard=false"])
    assert code == 2
    err = capsys.readouterr().err
    assert "depthseg train-toy: error: non-finite loss at step 3" in err and "no checkpoint was written yet" in err
    assert not ckpt.step_checkpoints(out)


def test_sigterm_checkpoints_at_a_step_boundary_and_resumes_exactly(tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = ["--config", str(REPO / "configs" / "toy.yaml"), f"train.output_dir={out}", "train.progress=false",
            "train.device=cpu", "train.schedule=constant", "train.checkpoint_every=0", "train.val_every=0",
            "train.monitor=", "train.log_every=1", "train.tensorboard=false", "toy.dropout=0.2", "train.workers=2"]
    cmd = [PYTHON, "-m", "depthseg", "train-toy", *args]
    # its own session, so that the signal goes to the whole process group (loader workers included),
    # as a scheduler's or a terminal's does
    proc = subprocess.Popen([*cmd, "train.steps=100000"], env=sub_env(), cwd=tmp_path, start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60
        while not ((out / "scalars.csv").is_file() and len(read_scalars(out / "scalars.csv")) > 30):
            assert proc.poll() is None, proc.communicate()[0]
            assert time.monotonic() < deadline
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            output, _ = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            pytest.fail(f"no exit within 60 s of SIGTERM:\n{proc.communicate()[0]}")
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM, output
    assert "stopped by SIGTERM" in output
    (step, path), = ckpt.step_checkpoints(out)
    assert 0 < step < 100000 and read_run_json(out)["status"] == "interrupted"
    assert read_run_json(out)["step"] == step
    # continuing for 3 more steps equals an uninterrupted run of step + 3 steps (constant rate, same config)
    done = subprocess.run([*cmd, f"train.steps={step + 3}", "--resume", "auto"], env=sub_env(), cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    ref = subprocess.run([PYTHON, "-m", "depthseg", "train-toy", *args, f"train.output_dir={tmp_path / 'ref'}",
                          f"train.steps={step + 3}"], env=sub_env(), cwd=tmp_path, capture_output=True, text=True,
                         timeout=60)
    assert ref.returncode == 0, ref.stderr
    assert_identical(model_state(out / "checkpoints" / "last.pt"), model_state(tmp_path / "ref/checkpoints/last.pt"))


class SignalAtValidation(ToyTask):
    """The toy task whose validation at ``at`` (the end of an epoch) receives SIGTERM."""

    def __init__(self, cfg, at: int) -> None:
        super().__init__(cfg)
        self.at = at

    def validation_step(self, model, batch, metrics):
        if self._step == self.at:  # the training steps taken so far
            self.at = -1
            signal.raise_signal(signal.SIGTERM)
        super().validation_step(model, batch, metrics)


def test_signal_between_epochs_stops_before_the_next_epoch(tmp_path: Path) -> None:
    # 4 steps an epoch; the signal comes while validating after step 4, when no batch is running: the next
    # epoch must not begin (it used to run one more step, and an empty epoch never reached the check)
    cfg = toy_config(tmp_path, steps=12, val_every=4)
    with time_limit(30):
        result = fit(SignalAtValidation(cfg.toy, at=4), cfg, log=lambda m: None)
    assert (result.status, result.step, result.epoch, result.exit_code) == ("interrupted", 4, 1, 143)
    assert [s for s, _ in ckpt.step_checkpoints(tmp_path)] == [4]
