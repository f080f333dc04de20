"""What the network depth sources (``psmnet``, ``ssdc``) share: released weights, device, batches of frames.

Options common to both (read in :func:`network_options`, the one place that parses them)::

    checkpoint=PATH   the released checkpoint file (required)
    name=FOLDER       the output folder under depth/ (default: the source's kind)
    device=auto|cpu|cuda   auto (default): CUDA when torch sees a GPU, else the CPU
    batch=N           frames a forward takes (default 0: 4 on CUDA, 1 on the CPU)
    tf32=0|1          allow TF32 convolutions on CUDA (default 0: full float32, as the official code ran)

The device, the batch size and TF32 are how the maps are computed, not what they are (to float32 rounding), so they
are not in ``source.json``: a folder can be filled by a GPU run and a CPU run alike (``--shard``). The checkpoint
file's name and SHA-256 are (not its path: the same file elsewhere is the same setting). The network is the fast
inference form (BatchNorm folded: ``optimize_for_inference``), loaded once per process (``--workers`` processes load
their own); frames of one size form one batch.
"""

from __future__ import annotations

import contextlib
import hashlib
from abc import abstractmethod
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from depthseg.depth.frame import Frame
from depthseg.depth.source import DepthSource, Options, SourceSpec, check_folder_name, parse_bool
from depthseg.errors import DepthsegError

DEVICES = ("auto", "cpu", "cuda")
CUDA_BATCH = 4


def sha256(path: Path) -> str:
    """Hex SHA-256 of a file (read in 1 MiB blocks)."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass(frozen=True)
class NetworkOptions:
    """The options every network source takes (see the module doc)."""

    checkpoint: str
    name: str | None = None
    device: str = "auto"
    batch: int = 0
    tf32: bool = False


def network_options(spec: SourceSpec, opts: Options) -> NetworkOptions:
    """Read the common options from a spec (the source's own are read from ``opts`` by the caller, then
    ``opts.done()``)."""
    if spec.arg is not None:
        raise DepthsegError(f"source {spec.text!r}: {spec.name} takes no ':ARG' (use ?checkpoint=PATH)")
    checkpoint = opts.get("checkpoint", "", str)
    name = opts.get("name", "", str) or None
    device = opts.get("device", "auto", str, DEVICES)
    batch = opts.get("batch", 0, int)
    tf32 = opts.get("tf32", False, parse_bool)
    if not checkpoint:
        raise DepthsegError(f"source {spec.text!r}: give the released weights, {spec.name}?checkpoint=PATH")
    if batch < 0:
        raise DepthsegError(f"source {spec.text!r}: option batch={batch} must be 0 (automatic) or positive")
    return NetworkOptions(checkpoint, name, device, batch, tf32)


def resolve_device(device: str) -> str:
    """``cpu`` or ``cuda`` for an option value (``auto``: CUDA when available)."""
    import torch

    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cuda" and not torch.cuda.is_available():
        raise DepthsegError("device=cuda: torch sees no CUDA device (use device=auto or device=cpu)")
    return device


@contextlib.contextmanager
def tf32_mode(allow: bool) -> Iterator[None]:
    """cuDNN's TF32 convolutions on or off inside the block (PyTorch's default is on), restored after."""
    import torch

    old = torch.backends.cudnn.allow_tf32
    torch.backends.cudnn.allow_tf32 = allow
    try:
        yield
    finally:
        torch.backends.cudnn.allow_tf32 = old


def same_size_runs(frames: Sequence[Frame], size: int) -> Iterator[list[int]]:
    """Indices of ``frames`` in groups of at most ``size`` frames of one shape (a batch is one tensor)."""
    by_shape: dict[tuple[int, int], list[int]] = {}
    for i, f in enumerate(frames):
        by_shape.setdefault(f.shape, []).append(i)
    for idx in by_shape.values():
        for k in range(0, len(idx), size):
            yield idx[k:k + size]


class NetworkSource(DepthSource):
    """A source that runs a released network over batches of frames.

    Subclasses set :attr:`kind`, implement :meth:`load_network` (the fast form on the CPU) and :meth:`forward`
    (a batch of frames of one size -> ``[B, H, W]`` metres), and may add settings to :meth:`settings`.
    """

    def __init__(self, options: NetworkOptions) -> None:
        self.options = options
        self.checkpoint = Path(options.checkpoint)
        if not self.checkpoint.is_file():
            raise DepthsegError(f"{self.checkpoint}: {self.kind} checkpoint file not found")
        self._name = check_folder_name(options.name, f"{self.kind} option name") if options.name else None
        self._sha = sha256(self.checkpoint)
        self.device = resolve_device(options.device)
        self._net = self._load()  # a wrong file fails here, before any folder is touched

    def _load(self):
        try:
            return self.load_network()
        except ValueError as e:  # the model packages' CheckpointError: one line naming the file and the key
            raise DepthsegError(str(e)) from None

    @abstractmethod
    def load_network(self):
        """The network in its inference form, on the CPU, from ``self.checkpoint`` (raises ValueError)."""

    @abstractmethod
    def forward(self, net, frames: Sequence[Frame], device: str) -> np.ndarray:
        """``[B, H, W] float32`` metres of frames of one size."""

    def settings(self) -> dict[str, Any]:
        """What, besides the checkpoint, determines the maps (``source.json``)."""
        return {}

    def default_name(self) -> str:
        return self.kind

    @property
    def name(self) -> str:
        return self._name or self.default_name()

    @property
    def batch_size(self) -> int:
        return self.options.batch or (CUDA_BATCH if self.device == "cuda" else 1)

    def config(self) -> dict[str, Any]:
        # the file's name and content, not its path: the same weights elsewhere are the same setting
        return {"kind": self.kind, "checkpoint": self.checkpoint.name, "sha256": self._sha, **self.settings()}

    def __getstate__(self) -> dict[str, Any]:  # worker processes load the network themselves
        return {**self.__dict__, "_net": None}

    def network(self):
        """The network on this source's device (loaded once a process)."""
        if self._net is None:
            self._net = self._load()
        if next(self._net.parameters()).device.type != self.device:
            self._net = self._net.to(self.device)
        return self._net

    def compute(self, frame: Frame) -> np.ndarray:
        return self.compute_batch([frame])[0]

    def compute_batch(self, frames: Sequence[Frame]) -> list[np.ndarray]:
        import torch

        out: list[np.ndarray | None] = [None] * len(frames)
        net = self.network()
        with torch.inference_mode(), tf32_mode(self.options.tf32):
            for idx in same_size_runs(frames, self.batch_size):
                maps = self.forward(net, [frames[i] for i in idx], self.device)
                for i, m in zip(idx, maps, strict=True):
                    out[i] = m
        return out  # type: ignore[return-value]
