"""Resuming a run: which checkpoint, where in the data, and what of the optimiser comes from the config.

Rank 0 chooses the checkpoint and every rank loads that one (:func:`agree_on_resume`). The position in the data
is the number of the epoch's samples already trained on (:func:`resume_position`), so a resume with another global
batch goes on with the epoch's next sample. The optimiser's and the scheduler's states come from the checkpoint,
but their hyper-parameters come from the config (:func:`restore_optimisation`): a resume with ``train.lr=...``,
``momentum``, ``weight_decay``, ``betas`` or ``eps`` changed trains with the new values (every group keeps its
``lr_scale``) and says so in one line. Changing ``train.optimizer`` itself is refused: its state cannot continue
another optimiser's.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from torch.optim import Optimizer
from torch.optim.lr_scheduler import LRScheduler

from depthseg.engine import checkpoint as ckpt
from depthseg.engine.distributed import DistInfo, all_gather_objects, broadcast_object
from depthseg.errors import DepthsegError


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        out.update(_flatten(v, key + ".") if isinstance(v, Mapping) else {key: v})
    return out


def config_changes(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """``key: old -> new`` for every dotted key whose value differs between two config dicts."""
    a, b = _flatten(old), _flatten(new)
    return [f"{k}: {a.get(k, '(absent)')!r} -> {b.get(k, '(absent)')!r}" for k in sorted(a.keys() | b.keys())
            if a.get(k) != b.get(k)]


def resume_position(state: Mapping[str, Any], batch_size: int, epoch_size: int,
                     say: Callable[[str], None]) -> tuple[int, int, int]:
    """``(step, epoch, sample_in_epoch)`` to continue from, for the run's (possibly new) global batch size.

    The position within an epoch is the number of the epoch's samples already trained on (all ranks together),
    so a resume with another ``train.batch_size`` (or world size) continues with the epoch's next sample, in
    batches of the new size. When fewer than one new batch is left, the epoch is complete: the next begins.
    """
    step, epoch = int(state["step"]), int(state["epoch"])
    old_batch = state.get("config", {}).get("train", {}).get("batch_size", batch_size)
    if "sample_in_epoch" in state:
        offset = int(state["sample_in_epoch"])
    else:  # checkpoints written before the position was stored in samples
        offset = int(state["batch_in_epoch"]) * old_batch
    if old_batch != batch_size:
        say(f"resume: train.batch_size {old_batch} -> {batch_size}: epoch {epoch} continues at its sample "
            f"{offset} of {epoch_size}, in batches of {batch_size}")
    if epoch_size - offset < batch_size:
        if offset:
            say(f"resume: the {max(epoch_size - offset, 0)} samples left in epoch {epoch} are fewer than one "
                f"batch of {batch_size}: continuing with epoch {epoch + 1}")
        epoch, offset = epoch + 1, 0
    return step, epoch, offset


def agree_on_resume(resume: str | Path | None, run_dir: Path, info: DistInfo) -> tuple[Path | None, dict | None]:
    """The checkpoint every rank resumes from: rank 0 chooses it, every rank loads that one file.

    With ``auto`` each rank choosing for itself could pick different steps (e.g. on nodes whose copies of the
    run folder differ), so rank 0 resolves ``resume`` (:func:`depthseg.engine.checkpoint.load_resume`) and
    broadcasts the path; then every rank loads it and the ranks check that they hold the same step. Any error
    (no such file on some node, disagreement, an existing run without ``resume``) is raised on every rank, so
    none waits forever for the others.

    Raises:
        DepthsegError: as described; the message names the rank when one rank failed.
    """
    choice: str | None = None
    error: str | None = None
    path: Path | None = None
    state: dict | None = None
    if info.is_main:
        try:
            if resume is None and ckpt.step_checkpoints(run_dir):
                raise DepthsegError(f"{run_dir} already holds checkpoints: pass --resume auto to continue it, "
                                    f"or choose another train.output_dir")
            path, state = ckpt.load_resume(resume, run_dir)
            choice = None if path is None else str(path)
        except DepthsegError as e:
            error = str(e)
    choice, error = broadcast_object((choice, error), info)
    if error is not None:
        raise DepthsegError(error)
    outcome: tuple[str, Any]
    try:
        if not info.is_main and choice is not None:
            path, state = Path(choice), ckpt.load_checkpoint(choice)
        outcome = ("ok", None if state is None else state["step"])
    except DepthsegError as e:
        outcome = ("error", str(e))
    everyone = all_gather_objects(outcome, info)
    for rank, (kind, what) in enumerate(everyone):
        if kind == "error":
            raise DepthsegError(f"resume: rank {rank}: {what} (every process must see rank 0's checkpoint)")
    if any(what != everyone[0][1] for _, what in everyone):
        steps = ", ".join(f"rank {r}: step {what}" for r, (_, what) in enumerate(everyone))
        raise DepthsegError(f"resume: the processes loaded different checkpoints from {choice} ({steps})")
    return path, state


#: what a resumable checkpoint holds beyond the weights.
RESUME_KEYS = ("step", "epoch", "optimizer", "scheduler", "scaler", "rng")


def check_resumable(path: Path, state: Mapping[str, Any]) -> None:
    """Refuse a checkpoint without training state (e.g. ``best.pt``, which holds weights only)."""
    absent = [k for k in RESUME_KEYS if k not in state]
    if absent:
        raise DepthsegError(f"{path}: not a resumable checkpoint (no {absent[0]}); resume from a step_<N>.pt or "
                            f"last.pt, or take its weights with the task's init_sources()")


def _plain(v: Any) -> Any:
    return tuple(v) if isinstance(v, list) else v


def _show(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, tuple):
        return "(" + ", ".join(map(_show, v)) + ")"
    return repr(v)


def _describe(changes: Mapping[tuple[str, Any, Any], list[str]], groups: int) -> str:
    parts = []
    for (key, old, new), names in changes.items():
        where = "" if len(names) == groups else f" ({', '.join(names)})"
        parts.append(f"{key} {_show(old)} -> {_show(new)}{where}")
    return ", ".join(parts)


def restore_optimisation(optimizer: Optimizer, scheduler: LRScheduler, scaler: torch.amp.GradScaler,
                         state: Mapping[str, Any], path: Path, group_names: Sequence[str],
                         say: Callable[[str], None]) -> None:
    """Load the optimiser, scheduler and scaler states of a checkpoint, keeping this config's hyper-parameters.

    ``optimizer`` and ``scheduler`` are freshly built from the current config, so their groups hold this run's
    values (``lr = train.lr * lr_scale``, momentum, weight decay, betas, eps, and whatever a task's
    ``param_groups`` sets). ``load_state_dict`` would put the checkpoint's values back; they are replaced by the
    fresh ones, in every group and in the scheduler's base rates, and the differences are printed in one line.
    The current rate itself (base rate times the schedule at this step) is the caller's to set.

    Raises:
        DepthsegError: another ``train.optimizer`` than the checkpoint's, or parameter groups that do not match.
    """
    old_name = state.get("config", {}).get("train", {}).get("optimizer")
    new_name = type(optimizer).__name__.lower()
    if old_name is not None and old_name != new_name:
        raise DepthsegError(f"{path}: train.optimizer {old_name} -> {new_name}: a resume cannot continue another "
                            f"optimiser's state; start a new run (init_sources() can take the weights)")
    fresh = [{k: v for k, v in g.items() if k not in ("params", "initial_lr")} for g in optimizer.param_groups]
    fresh_base = list(scheduler.base_lrs)
    try:
        optimizer.load_state_dict(state["optimizer"])
    except (ValueError, KeyError, IndexError) as e:
        raise DepthsegError(f"{path}: its optimiser state does not fit this run's parameter groups ({e})") from None
    scheduler.load_state_dict(state["scheduler"])
    scaler.load_state_dict(state["scaler"])

    changes: dict[tuple[str, Any, Any], list[str]] = {}
    for name, group, new, base, old_base in zip(group_names, optimizer.param_groups, fresh, fresh_base,
                                                 scheduler.base_lrs):
        if old_base != base:
            changes.setdefault(("lr", old_base, base), []).append(name)
        for key, value in new.items():
            if key != "lr" and _plain(group.get(key)) != _plain(value):
                changes.setdefault((key, _plain(group.get(key)), _plain(value)), []).append(name)
            group[key] = value
        group["initial_lr"] = base
    scheduler.base_lrs = fresh_base
    if changes:
        say("resume: optimiser settings come from the config, not the checkpoint: "
            + _describe(changes, len(optimizer.param_groups)))
