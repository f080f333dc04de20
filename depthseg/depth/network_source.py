"""What the network depth sources (``psmnet``, ``ssdc``) share: released weights, device, batches of frames.

Options common to both (:class:`NetworkParams`, read with :func:`read_params`), e.g.
``psmnet:checkpoint=weights/pretrained_model_KITTI2015.tar,batch=2``::

    checkpoint=PATH   the released checkpoint file (required)
    name=FOLDER       the output folder under depth/ (default: the source's kind)
    device=auto|cpu|cuda   auto (default): CUDA when torch sees a GPU, else the CPU
    batch=N           frames a forward takes (default 0: 4 on CUDA, 1 on the CPU)
    tf32=0|1          allow TF32 convolutions on CUDA (default 0: full float32, as the official code ran)

The device, the batch size and TF32 are how the maps are computed, not what they are (to float32 rounding), so they
are not in ``source.json``: a folder can be filled by a GPU run and a CPU run alike (``--shard``). The checkpoint
file's name and SHA-256 are (not its path: the same file elsewhere is the same setting). The network is the fast
inference form (BatchNorm folded: ``optimize_for_inference``), loaded once per process (``--workers`` processes load
their own); frames of one size form one batch. Building a source reads no file and asks torch nothing: the device
is resolved and the checkpoint read in :meth:`NetworkSource.bind`, before any output folder is made.
"""

from __future__ import annotations

import contextlib
from abc import abstractmethod
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np

from depthseg.depth.frame import Frame
from depthseg.depth.source import DepthSource, Options, SourceSpec, check_folder_name
from depthseg.errors import DepthsegError

DEVICES = ("auto", "cpu", "cuda")
CUDA_BATCH = 4

P = TypeVar("P", bound="NetworkParams")


@dataclass(frozen=True)
class NetworkParams:
    """The options every network source takes (see the module doc); a source's own params extend it and are read
    with ``Options(spec).fill(...)``."""

    checkpoint: str
    name: str = ""
    device: str = "auto"
    batch: int = 0
    tf32: bool = False


def read_params(spec: SourceSpec, params: type[P]) -> P:
    """``params`` (a :class:`NetworkParams` dataclass) filled from ``spec``: unknown options refused, ``device``
    one of :data:`DEVICES`, ``batch`` not negative, ``name`` a folder name. Reads no file.

    Raises:
        DepthsegError: a missing ``checkpoint``, an unknown or bad option.
    """
    if not dict(spec.params).get("checkpoint"):
        raise DepthsegError(f"source {spec.text!r}: give the released weights, {spec.name}:checkpoint=PATH")
    values = Options(spec).fill(params, choices={"device": DEVICES})
    if values.batch < 0:
        raise DepthsegError(f"source {spec.text!r}: option batch={values.batch} must be 0 (automatic) or positive")
    if values.name:
        check_folder_name(values.name, f"{spec.name} option name")
    return values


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

    Subclasses set :attr:`kind` and :attr:`params_type` (their options: :class:`NetworkParams` or a dataclass
    extending it), implement :meth:`load_network` (the fast form on the CPU) and :meth:`forward` (a batch of frames
    of one size -> ``[B, H, W]`` metres), and may add settings to :meth:`settings`.

    Building the source reads no file (its folder name comes from the options alone: ``depthseg run --plan`` needs
    no weights) and asks torch nothing; :meth:`bind` resolves the device (``device=cuda`` without CUDA refused) and
    reads the checkpoint, so a wrong file stops ``depthseg depth`` before any folder is made.
    """

    params_type: ClassVar[type[NetworkParams]] = NetworkParams

    def __init__(self, params: NetworkParams) -> None:
        self.params = params
        self.checkpoint = Path(params.checkpoint)
        self._device: str | None = None
        self._sha: str | None = None
        self._net = None

    @classmethod
    def from_spec(cls, spec: SourceSpec) -> NetworkSource:
        return cls(read_params(spec, cls.params_type))

    @abstractmethod
    def load_network(self):
        """The network in its inference form, on the CPU, from ``self.checkpoint`` (raises ValueError); records
        what the file tells (:meth:`settings`)."""

    @abstractmethod
    def forward(self, net, frames: Sequence[Frame], device: str) -> np.ndarray:
        """``[B, H, W] float32`` metres of frames of one size."""

    def settings(self) -> dict[str, Any]:
        """What, besides the checkpoint, determines the maps (``source.json``; read after :meth:`load`)."""
        return {}

    def default_name(self) -> str:
        """The output folder without ``name=``, from the options alone."""
        return self.kind

    @property
    def name(self) -> str:
        return self.params.name or self.default_name()

    @property
    def device(self) -> str:
        """``cpu`` or ``cuda`` (``device=auto`` resolved on first use).

        Raises:
            DepthsegError: ``device=cuda`` and torch sees no CUDA device.
        """
        if self._device is None:
            self._device = resolve_device(self.params.device)
        return self._device

    @property
    def batch_size(self) -> int:
        return self.params.batch or (CUDA_BATCH if self.device == "cuda" else 1)

    def load(self):
        """The network in its inference form on the CPU, read from the checkpoint once a process (its SHA-256 once).

        Raises:
            DepthsegError: the device cannot be had, the file is missing, or it is not this network's released
                checkpoint (one line naming the file and the first bad key).
        """
        if self._net is None:
            _ = self.device  # a device=cuda without CUDA is refused before the file is read
            if not self.checkpoint.is_file():
                raise DepthsegError(f"{self.checkpoint}: {self.kind} checkpoint file not found")
            try:
                self._net = self.load_network()
            except ValueError as e:  # the model packages' CheckpointError: one line naming the file and the key
                raise DepthsegError(str(e)) from None
            if self._sha is None:
                from depthseg.engine.checkpoint import file_sha256  # imports torch: only with the weights

                self._sha = file_sha256(self.checkpoint)
        return self._net

    def bind(self, layout: Any) -> None:
        """Resolve the device and read the checkpoint, so that a wrong file stops the run before any folder is
        made."""
        self.load()

    def config(self) -> dict[str, Any]:
        self.load()
        # the file's name and content, not its path: the same weights elsewhere are the same setting
        return {"kind": self.kind, "checkpoint": self.checkpoint.name, "sha256": self._sha, **self.settings()}

    def __getstate__(self) -> dict[str, Any]:  # worker processes load the network themselves
        return {**self.__dict__, "_net": None}

    def network(self):
        """The network on this source's device (loaded once a process)."""
        net = self.load()
        if next(net.parameters()).device.type != self.device:
            self._net = net = net.to(self.device)
        return net

    def compute(self, frame: Frame) -> np.ndarray:
        return self.compute_batch([frame])[0]

    def compute_batch(self, frames: Sequence[Frame]) -> list[np.ndarray]:
        import torch

        out: list[np.ndarray | None] = [None] * len(frames)
        net = self.network()
        with torch.inference_mode(), tf32_mode(self.params.tf32):
            for idx in same_size_runs(frames, self.batch_size):
                maps = self.forward(net, [frames[i] for i in idx], self.device)
                for i, m in zip(idx, maps, strict=True):
                    out[i] = m
        return out  # type: ignore[return-value]
