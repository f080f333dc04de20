"""Training checkpoints: plain dicts written atomically, loaded with ``weights_only=True``.

A checkpoint is a dict of tensors and primitives::

    {"version": 1, "step": int, "epoch": int, "sample_in_epoch": int (samples of the epoch trained on, all ranks),
     "model": state dict of the unwrapped module (no ``module.`` / ``_orig_mod.`` prefixes),
     "optimizer": ..., "scheduler": ..., "scaler": ..., "rng": [per-rank RNG states], "config": dict}

Files are ``<run>/checkpoints/step_<N>.pt`` (the newest ``keep_last`` are kept) and ``last.pt``, a hard link
to (or, where links are unsupported, a copy of) the newest. Each file is written by the project's atomic writer
(:func:`depthseg.io.atomic.atomic_write_bytes`): to a temporary name in the same folder, flushed and fsynced,
renamed into place, and the folder fsynced, so a crash or SIGKILL at any moment leaves every previously written
checkpoint intact.

``best.pt`` (written when ``train.monitor`` is set) holds the weights of the best validation so far:
``{"version", "step", "epoch", "model", "config", "monitor", "monitor_mode", "value", "metrics"}``, no optimiser
state (it is for evaluation; resume from a step checkpoint).

:class:`InitSource` and :func:`apply_init_source` copy weights from other checkpoints into a new model through an
explicit key map (SSMA's stage 2 takes both stage-1 encoders), separate from resuming.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
import shutil
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, BinaryIO

import torch
from torch import nn

from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_bytes, fsync_dir

#: format version of the checkpoint dict.
CHECKPOINT_VERSION = 1
CHECKPOINT_DIR = "checkpoints"
LAST_NAME = "last.pt"
BEST_NAME = "best.pt"
_STEP_RE = re.compile(r"^step_(\d+)\.pt$")


class _HookedFile:
    """A binary file that calls ``hook(bytes_written)`` after each write (for tests of interrupted writes)."""

    def __init__(self, f: Any, hook: Callable[[int], None]) -> None:
        self._f, self._hook, self._n = f, hook, 0

    def write(self, data: bytes) -> int:
        n = self._f.write(data)
        self._n += len(data)
        self._hook(self._n)
        return n

    def flush(self) -> None:
        self._f.flush()


def atomic_torch_save(obj: Any, path: str | Path, *, write_hook: Callable[[int], None] | None = None) -> Path:
    """``torch.save`` streamed into :func:`depthseg.io.atomic.atomic_write_bytes` (temporary file, fsync, rename).

    Args:
        obj: tensors and primitives. path: destination.
        write_hook: called with the bytes written so far after every write (tests pause or crash here).
    """

    def write(f: BinaryIO) -> None:
        torch.save(obj, _HookedFile(f, write_hook) if write_hook else f)

    return atomic_write_bytes(path, write)


def _link_last(src: Path, last: Path) -> None:
    """Point ``last`` at ``src`` atomically: a hard link under a temporary name renamed over ``last``."""
    tmp = last.with_name(f".{last.name}.{os.getpid()}.link")
    tmp.unlink(missing_ok=True)
    try:
        os.link(src, tmp)
    except OSError:
        shutil.copyfile(src, tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
    os.replace(tmp, last)
    fsync_dir(last.parent)


def step_checkpoints(run_dir: str | Path) -> list[tuple[int, Path]]:
    """``(step, path)`` of the run's complete step checkpoints, oldest first (temporary files excluded)."""
    folder = Path(run_dir) / CHECKPOINT_DIR
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _STEP_RE.match(p.name))]
    return sorted(found)


def save_checkpoint(run_dir: str | Path, state: dict[str, Any], *, keep_last: int = 1,
                    write_hook: Callable[[int], None] | None = None) -> Path:
    """Write ``state`` as ``step_<state['step']>.pt``, point ``last.pt`` at it, and prune older ones.

    Returns:
        The path of the step checkpoint.
    """
    folder = Path(run_dir) / CHECKPOINT_DIR
    path = atomic_torch_save(dict(state, version=CHECKPOINT_VERSION), folder / f"step_{state['step']:08d}.pt",
                             write_hook=write_hook)
    _link_last(path, folder / LAST_NAME)
    for _, old in step_checkpoints(run_dir)[:-keep_last]:
        if old != path:
            old.unlink(missing_ok=True)
    for stale in folder.glob(".step_*.pt.*.tmp"):  # left by a process killed mid-write (one writer a run)
        stale.unlink(missing_ok=True)
    return path


def _load_failure_reason(e: BaseException) -> str:
    """A short, safe reason why ``torch.load(..., weights_only=True)`` failed.

    PyTorch's own messages run over many lines and advise loading with ``weights_only=False``, which would
    execute whatever code a foreign pickle holds; this keeps only what identifies the problem.
    """
    text = str(e)
    if m := re.search(r"Unsupported global: GLOBAL (\S+)", text):
        return f"it holds a pickled {m.group(1)} object, not only tensors and plain data"
    if m := re.search(r"Unsupported operand (\d+)", text):
        return f"not a PyTorch file: pickle opcode {m.group(1)} is not accepted"
    if isinstance(e, EOFError):
        return "the file is empty or truncated"
    first = text.strip().splitlines()[0].split(". ")[0].rstrip(".") if text.strip() else ""
    if not first or "weights_only" in first.lower() or "weights only" in first.lower():
        return type(e).__name__
    return f"{type(e).__name__}: {first}"


def load_weights_only(path: str | Path, map_location: str | torch.device = "cpu") -> Any:
    """``torch.load(path, weights_only=True)``; a missing or foreign file is a one-line DepthsegError
    (``<path>: not a depthseg checkpoint (<reason>)``, never torch's advice to unpickle it unsafely)."""
    path = Path(path)
    if not path.is_file():
        raise DepthsegError(f"{path}: no such checkpoint")
    try:
        with warnings.catch_warnings():  # e.g. "Detected pickle protocol 4": the error below says it better
            warnings.filterwarnings("ignore", message="Detected pickle protocol", category=UserWarning)
            return torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # torch raises RuntimeError, UnpicklingError, EOFError, zipfile errors...
        raise DepthsegError(f"{path}: not a depthseg checkpoint ({_load_failure_reason(e)})") from e


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint with ``weights_only=True`` and check its version.

    Raises:
        DepthsegError: missing, unreadable or foreign file, in one line
            (``<path>: not a depthseg checkpoint (<reason>)``).
    """
    path = Path(path)
    state = load_weights_only(path, map_location)
    if not isinstance(state, dict) or state.get("version") != CHECKPOINT_VERSION:
        what = f"version {state.get('version')!r}" if isinstance(state, dict) and "version" in state else \
            f"a {type(state).__name__} without a version"
        raise DepthsegError(f"{path}: not a depthseg checkpoint of version {CHECKPOINT_VERSION} ({what})")
    return state


def load_resume(resume: str | Path | None, run_dir: str | Path) -> tuple[Path | None, dict[str, Any] | None]:
    """The checkpoint to resume from and its contents, or ``(None, None)`` for a fresh start.

    Args:
        resume: None (fresh start), a checkpoint path (must load), or ``auto``: the run's newest step
            checkpoint that loads (an unreadable newer one is skipped), or a fresh start when there is none,
            so that a job script can always pass ``--resume auto``.
        run_dir: the run folder searched by ``auto``.

    Raises:
        DepthsegError: an explicit path that does not load.
    """
    if resume is None:
        return None, None
    if str(resume) != "auto":
        return Path(resume), load_checkpoint(resume)
    for _, path in reversed(step_checkpoints(run_dir)):
        try:
            return path, load_checkpoint(path)
        except DepthsegError:
            continue
    return None, None


def save_best(run_dir: str | Path, state: dict[str, Any]) -> Path:
    """Write ``state`` (weights, config, step, the monitored value) atomically as ``checkpoints/best.pt``."""
    return atomic_torch_save(dict(state, version=CHECKPOINT_VERSION), Path(run_dir) / CHECKPOINT_DIR / BEST_NAME)


# ------------------------------------------------------------------------------------ initialisation from others


@dataclasses.dataclass(frozen=True)
class InitSource:
    """Weights copied from another checkpoint into a new model (a fresh start, not a resume).

    Attributes:
        path: a depthseg checkpoint (its ``model`` entry is read) or a file holding a plain state dict.
        key_map: source-key prefix -> destination prefix, e.g. ``{"encoder.": "rgb_encoder."}`` (``""`` maps
            every key). A source key takes the longest prefix it starts with; keys matching no prefix are
            ignored.
        strict: every mapped key must exist in the model with the same shape, and every prefix must match at
            least one source key; otherwise keys that do not fit are skipped (and counted in the message).
    """

    path: str
    key_map: Mapping[str, str]
    strict: bool = True


def file_sha256(path: str | Path) -> str:
    """The SHA-256 of a file, hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _source_state(path: Path) -> Mapping[str, torch.Tensor]:
    """The state dict an init source holds: a depthseg checkpoint's ``model``, or a plain state dict."""
    state = load_weights_only(path)
    if isinstance(state, dict) and "version" in state:
        return load_checkpoint(path)["model"]
    if isinstance(state, dict) and state and all(isinstance(v, torch.Tensor) for v in state.values()):
        return state
    raise DepthsegError(f"{path}: init source is neither a depthseg checkpoint nor a state dict of tensors")


def apply_init_source(model: nn.Module, source: InitSource, taken: dict[str, str] | None = None) -> dict[str, Any]:
    """Copy the mapped weights of ``source`` into ``model`` in place.

    Args:
        model: the freshly built (unwrapped) model.
        source: the file and its key map.
        taken: destination key -> the file that set it, shared by the sources of one run (two sources writing the
            same key is an error).

    Returns:
        ``{"path", "sha256", "tensors", "skipped"}`` for ``run.json``.

    Raises:
        DepthsegError: one line naming the file and the key: a missing file, a mapped key the model lacks or
            whose shape differs (strict), a prefix that matches no key (strict), or a key set by two sources.
    """
    path = Path(source.path)
    if not source.key_map:
        raise DepthsegError(f"{path}: InitSource with an empty key_map copies nothing (use {{'': ''}} for all keys)")
    weights = _source_state(path)
    own = model.state_dict()
    taken = {} if taken is None else taken
    prefixes = sorted(source.key_map, key=len, reverse=True)
    used: set[str] = set()
    copies: dict[str, tuple[str, torch.Tensor]] = {}
    skipped = 0
    for key, value in weights.items():
        prefix = next((p for p in prefixes if key.startswith(p)), None)
        if prefix is None:
            continue
        used.add(prefix)
        dest = source.key_map[prefix] + key[len(prefix):]
        problem = None
        if dest not in own:
            problem = f"key {key} -> {dest}: the model has no such key"
        elif own[dest].shape != value.shape:
            problem = (f"key {key} -> {dest}: shape {list(value.shape)} in the file, {list(own[dest].shape)} in "
                       f"the model")
        elif dest in taken:
            raise DepthsegError(f"{path}: key {key} -> {dest}: already set from {taken[dest]}")
        if problem is not None:
            if source.strict:
                raise DepthsegError(f"{path}: {problem} (InitSource strict=True)")
            skipped += 1
            continue
        copies[dest] = (key, value)
    unused = [p for p in source.key_map if p not in used]
    if unused and source.strict:
        raise DepthsegError(f"{path}: no key starts with {unused[0]!r} (key_map {dict(source.key_map)})")
    with torch.no_grad():
        for dest, (_, value) in copies.items():
            own[dest].copy_(value)  # the state dict's tensors share storage with the parameters and buffers
            taken[dest] = str(path)
    return {"path": str(path), "sha256": file_sha256(path), "key_map": dict(source.key_map),
            "tensors": len(copies), "skipped": skipped}
