"""``make gpu-check`` (bench/gpu_check.py) at a tiny size: on a machine without CUDA its one line and its CPU rows."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch

from tests.conftest import REPO
from tests.engine_helpers import sub_env

SCRIPT = REPO / "bench" / "gpu_check.py"
TINY = ["--size", "64x32", "--backbone", "resnet18", "--width", "0.125", "--batch", "2", "--steps", "4",
        "--runs", "1", "--infer-batches", "1"]


def _run(*argv: str) -> tuple[int, list[str]]:
    done = subprocess.run([sys.executable, str(SCRIPT), *TINY, *argv], env=sub_env(), capture_output=True, text=True,
                          timeout=600)
    return done.returncode, (done.stdout + done.stderr).splitlines()


def _table(lines: list[str]) -> dict[tuple[str, str, str], list[str]]:
    """``{(model, row, batch): the other cells}`` of the printed table."""
    rows = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in lines
            if ln.startswith("| ") and not ln.startswith("| model")]
    return {tuple(r[:3]): r[3:] for r in rows}


def test_gpu_check_cpu_rows():
    rc, lines = _run("--models", "adapnet", "--rows", "train,infer")
    assert rc == 0, "\n".join(lines[-30:])
    if not torch.cuda.is_available():
        assert lines[0].startswith("gpu-check: no CUDA device") and "running the CPU rows at 64x32" in lines[0]
    table = _table(lines)
    for row in ("train fp32", "train bf16 autocast", "train fp16 autocast + GradScaler", "train fp32 channels-last"):
        ms, per_s, _, loss, check = table["adapnet", row, "2"]
        assert float(ms) > 0 and float(per_s) > 0 and "->" in loss and check.startswith("ok"), (row, check)
    for form in ("fp32", "fp16 autocast", "channels-last", "optimize_for_inference"):
        ms, per_s, *_, check = table["adapnet", f"infer {form}", "1"]
        assert float(ms) > 0 and check == "ok", (form, check)
    compiled = table["adapnet", "train torch.compile", ""] if not torch.cuda.is_available() else None
    assert compiled is None or compiled[-1].startswith("not tried on the CPU")
    assert lines[-1] == "gpu-check: every row ok"


@pytest.mark.slow
def test_gpu_check_launch_rows():
    """torchrun train-seg with --stop-after and --resume, one DDP step in a process group, train.deterministic."""
    rc, lines = _run("--rows", "launch")
    assert rc == 0, "\n".join(lines[-30:])
    table = _table(lines)
    assert table["ssma", "torchrun train-seg: 1 step, stop, resume", ""][-1].startswith("ok: paused at 1, resumed to 2")
    backend = "nccl" if torch.cuda.is_available() else "gloo"
    assert table["ssma", "DDP step in a torchrun process group", ""][-1] == f"ok: {backend}, world size 1"
    assert table["ssma", "train.deterministic: two runs", ""][-1] == "ok: losses and weights bit-identical"
