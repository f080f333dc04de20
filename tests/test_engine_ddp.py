"""DistributedDataParallel with 2 Gloo processes on CPU (torchrun) equals 1 process with the same global batch.

The toy model runs without BatchNorm here (``toy.norm=none``): with per-process BatchNorm each process normalises
its 8 samples by their own statistics, which is a different function from normalising the 16 samples of the
global batch, so the two runs would legitimately differ. SyncBatchNorm (``train.sync_bn``) computes the global
statistics and would make them equal, but PyTorch implements it for CUDA only. What remains equal is exactly what
DDP promises: the all-reduced mean gradient of two halves of a batch equals the gradient of the whole batch, so
the weights agree to float32 rounding of the different summation order.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from depthseg.engine import checkpoint as ckpt
from depthseg.engine.config import load_config
from depthseg.engine.logs import read_run_json
from depthseg.engine.seeding import seed_everything
from depthseg.engine.toy import ToyConfig, ToyTask
from depthseg.engine.trainer import fit

from .engine_helpers import REPO, max_abs_diff, model_state, sub_env

STEPS = 20
TOLERANCE = 1e-6
TOY_YAML = REPO / "configs" / "toy.yaml"


def overrides(out: Path) -> list[str]:
    return [f"train.output_dir={out}", "train.progress=false", "train.device=cpu", f"train.steps={STEPS}",
            "train.tensorboard=false", "train.checkpoint_every=0", "train.val_every=0", "train.monitor=",
            "toy.norm=none"]


def torchrun(out: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "depthseg", "train-toy", "--config", str(TOY_YAML), *overrides(out), *extra]
    return subprocess.run(cmd, env=sub_env(), cwd=out.parent, capture_output=True, text=True, timeout=120)


@pytest.mark.slow
def test_two_gloo_processes_equal_one_process(tmp_path: Path) -> None:
    out = tmp_path / "ddp"
    # 10 steps = 2.5 epochs: the resumed half starts in the middle of an epoch on both ranks
    first = torchrun(out, "--stop-after", "10")
    # paused: each rank exits 3, which torchrun reports as a failed job (exit 1), so `train && evaluate` stops
    assert first.returncode != 0 and "exitcode  : 3" in first.stderr, first.stdout + first.stderr
    assert [s for s, _ in ckpt.step_checkpoints(out)] == [10]
    second = torchrun(out, "--resume", "auto")
    assert second.returncode == 0, second.stdout + second.stderr
    info = read_run_json(out)
    assert (info["world_size"], info["status"], info["step"]) == (2, "completed", STEPS)
    ddp = model_state(out / "checkpoints" / "last.pt")
    assert not any(k.startswith(("module.", "_orig_mod.")) for k in ddp)

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        cfg = load_config(ToyConfig, TOY_YAML, overrides(tmp_path / "single"))
        single = fit(ToyTask(cfg.toy), cfg, log=lambda m: None).model.state_dict()
    finally:
        torch.set_num_threads(threads)
    seed_everything(cfg.train.seed)
    start = ToyTask(cfg.toy).build_model().state_dict()  # the run's initial weights: training moved them far
    assert max_abs_diff(start, single) > 1e-2
    diff = max_abs_diff(ddp, single)
    print(f"max |DDP - single| = {diff:.3g}")
    assert diff <= TOLERANCE


AGREE = textwrap.dedent("""
    import json, sys
    from pathlib import Path
    import torch
    import torch.distributed as dist
    from depthseg.engine import checkpoint as ckpt
    from depthseg.engine.distributed import DistInfo
    from depthseg.engine.resume import agree_on_resume
    from depthseg.errors import DepthsegError

    rank, tmp = int(sys.argv[1]), Path(sys.argv[2])
    dist.init_process_group("gloo", init_method=f"file://{tmp}/rendezvous", rank=rank, world_size=2)
    info = DistInfo(rank, rank, 2, torch.device("cpu"))
    real_load = ckpt.load_checkpoint

    def attempt(resume, load=None):
        if load is not None and rank == 1:
            ckpt.load_checkpoint = load
        try:
            path, state = agree_on_resume(resume, tmp / f"node{rank}", info)  # each rank its own disk
            return ["ok", str(path), state["step"]]
        except DepthsegError as e:
            return ["error", str(e)]
        finally:
            ckpt.load_checkpoint = real_load

    def missing(path):
        raise DepthsegError(f"{path}: no such checkpoint")

    results = {"auto": attempt("auto"), "fresh": attempt(None), "unreadable": attempt("auto", missing),
               "different": attempt("auto", lambda path: {"step": 20})}
    dist.destroy_process_group()
    (tmp / f"result{rank}.json").write_text(json.dumps(results))
""")


def test_ranks_resume_from_the_checkpoint_rank_0_chose(tmp_path: Path) -> None:
    # node 1's copy of the run folder holds a newer step that node 0's lacks: rank 0's choice must win
    for node, steps in (("node0", (10,)), ("node1", (10, 20))):
        for step in steps:
            ckpt.save_checkpoint(tmp_path / node, {"step": step, "model": {}}, keep_last=5)
    procs = [subprocess.Popen([sys.executable, "-c", AGREE, str(rank), str(tmp_path)], env=sub_env(),
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for rank in (0, 1)]
    try:
        outputs = [p.communicate(timeout=60)[0] for p in procs]  # a rank left waiting would time out here
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    assert [p.returncode for p in procs] == [0, 0], outputs
    r0, r1 = (json.loads((tmp_path / f"result{rank}.json").read_text()) for rank in (0, 1))
    chosen = str(tmp_path / "node0" / ckpt.CHECKPOINT_DIR / "step_00000010.pt")
    assert r0["auto"] == r1["auto"] == ["ok", chosen, 10]
    for name, message in (("fresh", "node0 already holds checkpoints: pass --resume auto"),
                          ("unreadable", f"resume: rank 1: {chosen}: no such checkpoint"),
                          ("different", "resume: the processes loaded different checkpoints")):
        assert r0[name][0] == r1[name][0] == "error" and r0[name][1] == r1[name][1], (name, r0[name], r1[name])
        assert message in r0[name][1], (name, r0[name])
