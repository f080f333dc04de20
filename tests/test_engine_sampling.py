"""The resumable distributed sampler, per-sample seeding (CPU generator only), deterministic cuBLAS."""

from __future__ import annotations

import os

import pytest
import torch
from torch.utils.data import DataLoader, DistributedSampler

from depthseg.engine.sampling import ResumableSampler
from depthseg.engine.seeding import SeededSamples, derive_seed, deterministic_cuda_setup
from depthseg.engine.toy import ToyRegression
from depthseg.errors import DepthsegError


def test_two_ranks_cover_the_single_process_batches() -> None:
    data = list(range(40))
    one = list(ResumableSampler(data, num_replicas=1, rank=0, seed=3))
    r0 = list(ResumableSampler(data, num_replicas=2, rank=0, seed=3))
    r1 = list(ResumableSampler(data, num_replicas=2, rank=1, seed=3))
    assert sorted(i for i, _ in one) == data
    for step in range(5):  # global batch 8 = 4 a rank
        assert sorted(one[8 * step:8 * step + 8]) == sorted(r0[4 * step:4 * step + 4] + r1[4 * step:4 * step + 4])
    assert all(s == derive_seed(3, 0, i) for i, s in one)


def test_set_start_and_epochs() -> None:
    s = ResumableSampler(list(range(10)), num_replicas=1, rank=0, seed=0)
    s.set_epoch(2)
    full = list(s)
    s.set_start(7)
    assert list(s) == full[7:] and len(s) == 3
    s.set_epoch(3)
    assert len(s) == 10 and list(s) != full  # a new epoch: new order, start reset


def test_start_is_a_global_sample_whatever_the_world_size() -> None:
    data = list(range(43))  # 42 usable samples on 2 or 3 ranks, 43 on 1
    for world in (1, 2, 3):
        ranks = [ResumableSampler(data, num_replicas=world, rank=r, seed=3) for r in range(world)]
        for s in ranks:
            s.set_epoch(1)
        reference = []
        for r in range(world):
            torch_sampler = DistributedSampler(data, world, r, shuffle=True, seed=3, drop_last=True)
            torch_sampler.set_epoch(1)
            reference.append(list(torch_sampler))
        for r, s in enumerate(ranks):  # from the start: PyTorch's own split
            assert [i for i, _ in s] == reference[r]
        order = torch.randperm(43, generator=torch.Generator().manual_seed(3 + 1)).tolist()[:len(ranks[0]) * world]
        for start in (1, 7, 16, 40):  # e.g. 7 samples trained on by another batch size or world size
            for s in ranks:
                s.set_start(start)
            shares = [[i for i, _ in s] for s in ranks]
            assert {len(x) for x in shares} == {len(ranks[0])} == {(len(order) - start) // world}
            steps = len(shares[0])  # per-rank batch 1: step k takes sample start + k * world + r
            assert [shares[k % world][k // world] for k in range(steps * world)] == order[start:start + steps * world]


def test_augmentation_depends_on_sample_not_on_workers() -> None:
    data = SeededSamples(ToyRegression(12, 4, jitter=0.5, seed=0))
    sampler = ResumableSampler(data, num_replicas=1, rank=0, seed=5)
    before = torch.get_rng_state()
    # with its own generator (as the trainer passes), the loader leaves the main process's stream untouched
    a = torch.cat([b["x"] for b in DataLoader(data, batch_size=4, sampler=sampler, generator=torch.Generator())])
    assert torch.equal(torch.get_rng_state(), before)
    b = torch.cat([b["x"] for b in DataLoader(data, batch_size=4, sampler=sampler, num_workers=2)])
    assert torch.equal(a, b)
    sampler.set_epoch(1)
    c = torch.cat([b["x"] for b in DataLoader(data, batch_size=4, sampler=sampler)])
    assert not torch.equal(torch.sort(a, 0).values, torch.sort(c, 0).values)  # new epoch, new jitter


def test_scalar_log_drops_rows_after_the_resumed_step(tmp_path) -> None:
    from depthseg.engine.logs import ScalarLog, read_scalars

    log = ScalarLog(tmp_path, resume_step=None, tensorboard=False)
    for step in (1, 2, 3, 4):
        log.write(step, {"train/total": step / 10})
    log.close()
    log = ScalarLog(tmp_path, resume_step=2, tensorboard=False)  # the run died after logging 3, 4
    log.write(3, {"train/total": 0.33})
    log.close()
    assert read_scalars(tmp_path / "scalars.csv") == [(1, "train/total", 0.1), (2, "train/total", 0.2),
                                                      (3, "train/total", 0.33)]


def test_seeded_samples_leave_cuda_generators_alone(monkeypatch) -> None:
    # torch.manual_seed reseeds every CUDA generator as well (queued when CUDA is not started yet): on a GPU each
    # sample would reset the training process's GPU random stream
    calls: list[int] = []
    monkeypatch.setattr(torch.cuda, "manual_seed_all", lambda seed: calls.append(seed))
    monkeypatch.setattr(torch.cuda, "manual_seed", lambda seed: calls.append(seed))
    data = SeededSamples(ToyRegression(4, 2, jitter=0.5, seed=0))
    first = data[(1, 77)]["x"]
    assert torch.equal(first, data[(1, 77)]["x"]) and not torch.equal(first, data[(1, 78)]["x"])
    assert calls == []


def test_deterministic_cuda_sets_or_requires_the_cublas_workspace(monkeypatch) -> None:
    monkeypatch.delenv("CUBLAS_WORKSPACE_CONFIG", raising=False)
    monkeypatch.setattr(torch.cuda, "is_initialized", lambda: False)
    assert deterministic_cuda_setup() is True  # CUDA not started yet: set here, in time for cuBLAS
    assert os.environ["CUBLAS_WORKSPACE_CONFIG"] == ":4096:8"
    assert deterministic_cuda_setup() is False  # already right
    monkeypatch.setenv("CUBLAS_WORKSPACE_CONFIG", ":0:0")
    with pytest.raises(DepthsegError, match="CUBLAS_WORKSPACE_CONFIG=:0:0 is not deterministic"):
        deterministic_cuda_setup()
    monkeypatch.delenv("CUBLAS_WORKSPACE_CONFIG")
    monkeypatch.setattr(torch.cuda, "is_initialized", lambda: True)
    with pytest.raises(DepthsegError, match="set CUBLAS_WORKSPACE_CONFIG=:4096:8 before the process starts"):
        deterministic_cuda_setup()
