"""Reading a released checkpoint file and checking its state_dict against a network, key by key.

Both input networks' converters go through here, so a wrong file gives the same kind of one-line
:class:`CheckpointError` naming the file and the first offending key.
"""

from __future__ import annotations

import argparse
import pickle
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from torch import nn

OPTIONAL_SUFFIX = ".num_batches_tracked"  # checkpoints saved before torch 0.4.1 have none; eval mode never reads it


class CheckpointError(ValueError):
    """A file that is not the checkpoint it should be; the message is one line naming the file."""


class _Unused:
    """Stands in for objects of a checkpoint that no loader here needs (SSDC's ``metrics.Result``)."""


# What the official training scripts pickle besides tensors and plain values: SSDC's main.py saves its
# argparse.Namespace and its best metrics.Result (loaded as a stand-in: the official module need not exist).
# Allowed for every input network, so that one network's file handed to the other's loader says what it holds.
RELEASE_GLOBALS = (argparse.Namespace, (_Unused, "metrics.Result"))


def _first_line(error: BaseException) -> str:
    """The informative line of a (possibly multi-line) error from ``torch.load``."""
    lines = [ln.strip() for ln in str(error).splitlines() if ln.strip()]
    for ln in lines:  # the weights-only unpickler names the refused global on a line of its own
        if "GLOBAL" in ln or "Unsupported" in ln:
            return ln
    return lines[0] if lines else type(error).__name__


def read_checkpoint(path: str | Path, safe_globals: Sequence[Callable | tuple[Callable, str]] = RELEASE_GLOBALS,
                    map_location: str | torch.device = "cpu") -> Any:
    """``torch.load(path, weights_only=True)``, any failure as one :class:`CheckpointError` line.

    Args:
        path: the file.
        safe_globals: classes the file may hold besides tensors and plain containers (``torch.serialization``'s
            allow-list form; ``(stand_in, "module.Class")`` lets a class whose module is not importable load as
            the stand-in); by default :data:`RELEASE_GLOBALS`.
        map_location: where tensors go.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint file not found")
    try:
        with torch.serialization.safe_globals(list(safe_globals)):
            return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as e:
        line = _first_line(e).split(". Please")[0].removeprefix("WeightsUnpickler error: ")
        if "GLOBAL" in line:  # a checkpoint, but with objects the weights-only loader does not build
            raise CheckpointError(f"{path}: holds objects other than tensors and plain values, which the weights-only "
                                  f"loader refuses ({line})") from None
        raise CheckpointError(f"{path}: not a PyTorch checkpoint ({line})") from None
    except (RuntimeError, EOFError, OSError, ValueError, KeyError, AttributeError, TypeError) as e:
        raise CheckpointError(f"{path}: not a PyTorch checkpoint ({type(e).__name__}: {_first_line(e)})") from None


def _same(key: str) -> str:
    return key


def check_state_dict(path: str | Path, state: Mapping[str, Any], model: nn.Module, what: str,
                     file_key: Callable[[str], str] = _same) -> dict[str, Any]:
    """``state`` checked against ``model.state_dict()``: same keys (``*.num_batches_tracked`` may be absent),
    tensors of the same shapes; floating tensors cast to the model's dtype.

    Args:
        file_key: a model key as the file spells it (PSMNet's files prefix ``module.``), for the messages.

    Raises:
        CheckpointError: names ``path``, ``what`` and the first missing, unexpected or mis-shaped key.
    """
    expected = model.state_dict()
    for key, value in state.items():
        if key not in expected:
            raise CheckpointError(f"{path}: unexpected key {file_key(key)!r} (not in the {what})")
        if not isinstance(value, torch.Tensor):
            raise CheckpointError(f"{path}: key {file_key(key)!r} holds a {type(value).__name__}, not a tensor")
        if tuple(value.shape) != tuple(expected[key].shape):
            raise CheckpointError(f"{path}: key {file_key(key)!r} has shape {tuple(value.shape)}, the {what} needs "
                                  f"{tuple(expected[key].shape)}")
    for key in expected:
        if key not in state and not key.endswith(OPTIONAL_SUFFIX):
            raise CheckpointError(f"{path}: missing key {file_key(key)!r} of the {what}")
    return {k: v.to(expected[k].dtype) if v.is_floating_point() else v for k, v in state.items()}


def load_checked(path: str | Path, state: Mapping[str, Any], model: nn.Module, what: str,
                 file_key: Callable[[str], str] = _same) -> nn.Module:
    """``model`` with ``state`` loaded after :func:`check_state_dict`, in eval mode."""
    model.load_state_dict(check_state_dict(path, state, model, what, file_key), strict=False)  # checked above
    return model.eval()


def tensor_dict(path: str | Path, obj: Any, key: str, writer: str) -> Mapping[str, torch.Tensor]:
    """``obj[key]``, a mapping of names to tensors, or a :class:`CheckpointError` saying what the file holds."""
    if not isinstance(obj, Mapping):
        raise CheckpointError(f"{path}: holds a {type(obj).__name__}, not the dict {writer} writes")
    if key not in obj:
        found = ", ".join(map(repr, list(obj)[:6])) or "nothing"
        raise CheckpointError(f"{path}: no {key!r} entry (the dict {writer} writes has one; found {found})")
    state = obj[key]
    if not isinstance(state, Mapping) or not all(isinstance(k, str) for k in state):
        raise CheckpointError(f"{path}: {key!r} is a {type(state).__name__}, not a state_dict")
    return state
