"""One seed for every random number generator, seeded data loading, and RNG states as checkpoint data.

RNG states are stored as tensors and primitives only, so that checkpoints load with ``weights_only=True``.
"""

from __future__ import annotations

import hashlib
import os
import random
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from depthseg.engine.signals import shield_worker
from depthseg.errors import DepthsegError

#: the cuBLAS workspace settings PyTorch accepts as deterministic.
CUBLAS_DETERMINISTIC = (":4096:8", ":16:8")


def derive_seed(*parts: int | str) -> int:
    """A 63-bit seed mixed from ``parts`` (e.g. run seed, epoch, sample index), stable across processes."""
    digest = hashlib.blake2b(repr(parts).encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") & ((1 << 63) - 1)


def seed_everything(seed: int) -> None:
    """Seed Python's ``random``, NumPy's global generator and torch (CPU and every CUDA device)."""
    random.seed(seed)
    np.random.seed(seed % (1 << 32))
    torch.manual_seed(seed)


def worker_init_fn(worker_id: int) -> None:
    """Seed ``random`` and NumPy in a data loader worker from torch's per-worker seed; ignore SIGINT/SIGTERM.

    torch already seeds each worker's torch generator with ``base_seed + worker_id``, where ``base_seed``
    comes from the loader's ``generator``; NumPy and ``random`` would otherwise be copies of the parent's.
    Workers also outlive the SIGINT/SIGTERM that a terminal or a scheduler sends to every process of the job
    (see :func:`depthseg.engine.signals.shield_worker`), so the training process can finish its step.
    """
    shield_worker()
    seed = torch.initial_seed()
    random.seed(seed)
    np.random.seed(seed % (1 << 32))


class SeededSamples(Dataset):
    """A dataset wrapper that makes each sample's random augmentation a function of (seed, epoch, index).

    The sampler (:class:`depthseg.engine.sampling.ResumableSampler`) yields ``(index, sample_seed)`` keys;
    before reading sample ``index`` this wrapper seeds ``random``, NumPy and torch's CPU generator with
    ``sample_seed`` and restores the caller's generator states afterwards. CUDA generators are left alone
    (``torch.manual_seed`` would reseed every one of them for each sample, resetting the GPU's random stream in
    the training process): a dataset's augmentation draws on the CPU. A sample's augmentation therefore does not
    depend on the number of workers, the world size, or where in an epoch a resumed run starts, which is what
    makes resumption exact with worker processes.

    Args:
        dataset: a map-style dataset whose ``__getitem__`` may draw from ``random``, ``np.random`` or torch.
    """

    def __init__(self, dataset: Dataset) -> None:
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)  # type: ignore[arg-type]

    def __getitem__(self, key: tuple[int, int]) -> Any:
        index, seed = key
        py_state, np_state, torch_state = random.getstate(), np.random.get_state(), torch.get_rng_state()
        try:
            random.seed(seed)
            np.random.seed(seed % (1 << 32))
            torch.default_generator.manual_seed(seed)  # the CPU generator only
            return self.dataset[index]
        finally:
            random.setstate(py_state)
            np.random.set_state(np_state)
            torch.set_rng_state(torch_state)


def rng_state() -> dict[str, Any]:
    """The states of ``random``, NumPy's global generator, torch CPU and CUDA, as tensors and primitives."""
    version, mt, gauss = random.getstate()
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    state: dict[str, Any] = {
        "python": {"version": version, "state": torch.tensor(mt, dtype=torch.int64), "gauss": gauss},
        "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "cached": float(cached)},
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore the states captured by :func:`rng_state`."""
    py = state["python"]
    random.setstate((py["version"], tuple(int(x) for x in py["state"].tolist()), py["gauss"]))
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached"]))
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def deterministic_cuda_setup() -> bool:
    """Make cuBLAS deterministic for ``train.deterministic`` on CUDA, or explain why it cannot be.

    cuBLAS reads ``CUBLAS_WORKSPACE_CONFIG`` when PyTorch first uses it; with deterministic algorithms on and the
    variable unset, PyTorch fails at the first matrix product. When CUDA has not started in this process the
    variable is set here (to ``:4096:8``); when it has, it may be too late, so that is an error.

    Returns:
        True when this call set the variable (the caller says so).

    Raises:
        DepthsegError: the variable holds another value, or is unset after CUDA started.
    """
    value = os.environ.get("CUBLAS_WORKSPACE_CONFIG")
    if value in CUBLAS_DETERMINISTIC:
        return False
    if value is not None:
        raise DepthsegError(f"train.deterministic on CUDA: CUBLAS_WORKSPACE_CONFIG={value} is not deterministic "
                            f"(use {CUBLAS_DETERMINISTIC[0]} or {CUBLAS_DETERMINISTIC[1]})")
    if torch.cuda.is_initialized():
        raise DepthsegError(f"train.deterministic on CUDA: set CUBLAS_WORKSPACE_CONFIG={CUBLAS_DETERMINISTIC[0]} "
                            f"before the process starts (CUDA was already in use when training began)")
    os.environ["CUBLAS_WORKSPACE_CONFIG"] = CUBLAS_DETERMINISTIC[0]
    return True
