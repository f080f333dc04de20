"""Engine configuration: frozen dataclasses and the small YAML loader at the command line's edge.

The dataclasses are the source of truth. A task's config is a frozen dataclass whose fields are sections,
e.g. ``ScadcConfig(train: TrainConfig, model: ScadcModelConfig, data: KittiDataConfig)``; the engine reads
only the ``train`` section. :func:`load_config` reads one YAML file (optionally naming one ``base`` file),
applies dotted command-line overrides (``train.lr=1e-3``) and checks every key and type against the
dataclass, naming the dotted key in each error. :func:`config_to_yaml` writes the resolved config.
A section that renamed a key lists it in a class attribute ``RENAMED_KEYS = {"old": "new"}``: the old key is then
refused with a one-line error naming the new one (in files and in overrides), never read silently.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, TypeVar

import yaml

from depthseg.errors import DepthsegError

T = TypeVar("T")

#: the key of a YAML file that names its (at most one) base file, relative to the file itself.
BASE_KEY = "base"


class ConfigError(DepthsegError, ValueError):
    """A config file or override that does not match the config dataclass; the message names the dotted key."""


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """The engine's section (``train:``) of every training config.

    Attributes:
        steps: optimiser steps of the whole run; 0 means ``epochs`` full passes over the training set.
        epochs: passes over the training set, used when ``steps`` is 0.
        batch_size: global batch size, split evenly over the processes of a distributed run (so a config
            gives the same optimisation on 1 or N processes); must be divisible by the world size.
        lr: base learning rate (multiplied by a parameter group's ``lr_scale`` and by the schedule).
        optimizer: ``sgd``, ``adam`` or ``adamw``.
        momentum: SGD momentum. nesterov: SGD Nesterov momentum.
        weight_decay: L2 penalty (SGD, Adam) or decoupled weight decay (AdamW).
        betas: Adam/AdamW betas. eps: Adam/AdamW epsilon.
        schedule: ``poly`` (lr * (1 - t/T)^power), ``step`` (lr * gamma^floor(t/every)) or ``constant``.
        poly_power: power of ``poly`` (0.9 in SSMA/AdapNet++).
        step_gamma: factor of ``step`` (SCADC: 0.9).
        step_every: steps between ``step`` decays; 0 means ``step_every_epochs`` epochs.
        step_every_epochs: epochs between ``step`` decays when ``step_every`` is 0 (SCADC: 100).
        warmup_steps: linear warm-up from ``warmup_factor * lr`` over this many steps (0 = off).
        warmup_factor: starting fraction of the warm-up.
        grad_clip: clip the global gradient norm to this value (0 = off).
        amp: ``none``, ``bf16`` or ``fp16`` (fp16 uses a gradient scaler); CUDA only, off on CPU.
        sync_bn: convert BatchNorm layers to SyncBatchNorm in distributed CUDA runs.
        find_unused_parameters: passed to DistributedDataParallel (models with unused branches).
        device: ``auto`` (CUDA when available), ``cpu`` or ``cuda``.
        deterministic: ``torch.use_deterministic_algorithms(True)`` (and cuDNN deterministic).
        seed: the one seed of every random number generator of the run.
        workers: data loader worker processes per training process.
        output_dir: folder of the run (checkpoints, logs, resolved config, run.json).
        checkpoint_every: steps between checkpoints (0 = only at the end and on interruption).
        keep_last: how many step checkpoints to keep (at least 1); ``last.pt`` always names the newest.
        val_every: steps between validations (0 = off); a validation also runs at the end when > 0.
        monitor: the validation value that picks ``checkpoints/best.pt``, e.g. ``val/miou`` (empty = no best
            checkpoint); needs ``val_every > 0``.
        monitor_mode: ``max`` (higher is better, e.g. mIoU) or ``min`` (e.g. RMSE).
        log_every: steps between scalar log rows (averages over the interval).
        tensorboard: also write TensorBoard events when the ``tensorboard`` package is importable.
        progress: show a tqdm bar on rank 0.
    """

    steps: int = 0
    epochs: int = 1
    batch_size: int = 8
    lr: float = 1e-3
    optimizer: Literal["sgd", "adam", "adamw"] = "sgd"
    momentum: float = 0.9
    nesterov: bool = False
    weight_decay: float = 0.0
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-8
    schedule: Literal["poly", "step", "constant"] = "poly"
    poly_power: float = 0.9
    step_gamma: float = 0.1
    step_every: int = 0
    step_every_epochs: int = 0
    warmup_steps: int = 0
    warmup_factor: float = 0.001
    grad_clip: float = 0.0
    amp: Literal["none", "bf16", "fp16"] = "none"
    sync_bn: bool = False
    find_unused_parameters: bool = False
    device: Literal["auto", "cpu", "cuda"] = "auto"
    deterministic: bool = False
    seed: int = 0
    workers: int = 0
    output_dir: str = "runs/default"
    checkpoint_every: int = 1000
    keep_last: int = 1
    val_every: int = 0
    monitor: str = ""
    monitor_mode: Literal["max", "min"] = "max"
    log_every: int = 50
    tensorboard: bool = True
    progress: bool = True

    def __post_init__(self) -> None:
        checks = [
            (self.steps >= 0, "train.steps: must be >= 0"),
            (self.steps > 0 or self.epochs > 0, "train.epochs: must be > 0 when train.steps is 0"),
            (self.batch_size > 0, "train.batch_size: must be > 0"),
            (self.lr > 0, "train.lr: must be > 0"),
            (self.schedule != "step" or self.step_every > 0 or self.step_every_epochs > 0,
             "train.step_every: schedule 'step' needs train.step_every or train.step_every_epochs > 0"),
            (self.warmup_steps >= 0, "train.warmup_steps: must be >= 0"),
            (0 < self.warmup_factor <= 1, "train.warmup_factor: must be in (0, 1]"),
            (self.grad_clip >= 0, "train.grad_clip: must be >= 0 (0 = off)"),
            (self.workers >= 0, "train.workers: must be >= 0"),
            (self.checkpoint_every >= 0, "train.checkpoint_every: must be >= 0"),
            (self.keep_last >= 1, "train.keep_last: must be >= 1"),
            (self.val_every >= 0, "train.val_every: must be >= 0"),
            (not self.monitor or self.monitor.startswith("val/"),
             f"train.monitor: {self.monitor!r} is not a validation value (e.g. val/miou; empty = off)"),
            (not self.monitor or self.val_every > 0,
             f"train.monitor: {self.monitor} needs train.val_every > 0 (or train.monitor= to turn it off)"),
            (self.log_every >= 1, "train.log_every: must be >= 1"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(message)


# ---------------------------------------------------------------------------------------------------- loading


def _type_name(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"


def _convert(value: Any, tp: Any, key: str) -> Any:
    """Check ``value`` (parsed YAML) against the annotation ``tp`` and return it converted (lists to tuples)."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a mapping (section {tp.__name__}), got {_type_name(value)}")
        return _build(tp, value, key)
    if origin is Literal:
        if value not in args or type(value) is not type(args[0]):
            raise ConfigError(f"{key}: expected one of {', '.join(map(repr, args))}, got {_type_name(value)}")
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for option in args:
            if option is type(None):
                continue
            try:
                return _convert(value, option, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{key}: {_type_name(value)} matches none of {tp}")
    if origin is tuple:
        if not isinstance(value, Sequence) or isinstance(value, str):
            raise ConfigError(f"{key}: expected a list, got {_type_name(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{key}: expected a list of {len(args)} items, got {len(value)}")
        return tuple(_convert(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected bool, got {_type_name(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected int, got {_type_name(value)}")
        return value
    if tp is float:
        # YAML 1.1 reads "1e-3" as a string (no dot); accept it, as a user means a float there.
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected float, got {_type_name(value)}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected str, got {_type_name(value)}")
        return value
    raise ConfigError(f"{key}: unsupported annotation {tp!r} in the config dataclass")  # a programming error


def _renamed(cls: type, name: str, prefix: str) -> str | None:
    """The new dotted key of ``name`` when section ``cls`` renamed it (its ``RENAMED_KEYS``), else None."""
    new = getattr(cls, "RENAMED_KEYS", {}).get(name)
    return None if new is None else f"{prefix}.{new}" if prefix else new


def _build(cls: type[T], data: Mapping[str, Any], prefix: str = "") -> T:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = [k for k in data if k not in fields]
    if unknown:
        key = f"{prefix}.{unknown[0]}" if prefix else str(unknown[0])
        if (renamed := _renamed(cls, str(unknown[0]), prefix)) is not None:
            raise ConfigError(f"{key}: renamed to {renamed}")
        raise ConfigError(f"{key}: unknown key (valid keys{' of ' + prefix if prefix else ''}: "
                          f"{', '.join(fields)})")
    kwargs = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in data:
            kwargs[name] = _convert(data[name], hints[name], key)
        elif dataclasses.is_dataclass(hints[name]) and f.default is dataclasses.MISSING \
                and f.default_factory is dataclasses.MISSING:
            kwargs[name] = _build(hints[name], {}, key)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{key}: missing required key")
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{prefix or cls.__name__}: {e}") from e


def config_from_dict(cls: type[T], data: Mapping[str, Any]) -> T:
    """Build the frozen dataclass ``cls`` from nested plain data, checking every key and type.

    Raises:
        ConfigError: unknown key, missing required key or wrong type, naming the dotted key.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"expected a mapping at the top of the config, got {_type_name(data)}")
    return _build(cls, data)


def config_to_dict(config: Any) -> dict[str, Any]:
    """Nested plain data (dicts, lists, primitives) of a config dataclass, e.g. for a checkpoint."""

    def plain(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        return v

    return plain(dataclasses.asdict(config))


def config_to_yaml(config: Any) -> str:
    """The resolved config as YAML that :func:`load_config` reads back to an equal dataclass."""
    return yaml.safe_dump(config_to_dict(config), sort_keys=False, default_flow_style=None)


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise ConfigError(f"{path}: cannot read config ({e.strerror})") from e
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        what = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ConfigError(f"{path}: not valid YAML ({where}{what})") from e
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top, got {type(data).__name__}")
    return data


def _merge(base: dict[str, Any], child: Mapping[str, Any]) -> dict[str, Any]:
    """Child values replace base values key by key; mappings merge recursively, lists are replaced whole."""
    out = dict(base)
    for k, v in child.items():
        out[k] = _merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), dict) else v
    return out


def _schema_type(cls: type, dotted: str) -> Any:
    """The annotation at ``dotted`` in ``cls``; raises ConfigError naming the first unknown part."""
    tp: Any = cls
    parts = dotted.split(".")
    for i, part in enumerate(parts):
        if not dataclasses.is_dataclass(tp):
            raise ConfigError(f"override {dotted}: {'.'.join(parts[:i])} is not a section")
        hints = typing.get_type_hints(tp)
        if part not in hints:
            if (renamed := _renamed(tp, part, ".".join(parts[:i]))) is not None:
                raise ConfigError(f"override {dotted}: renamed to {renamed}")
            where = ".".join(parts[:i]) or "the top level"
            raise ConfigError(f"override {dotted}: unknown key {'.'.join(parts[:i + 1])!r} "
                              f"(valid keys of {where}: {', '.join(hints)})")
        tp = hints[part]
    return tp


def _strip_key(message: str, key: str) -> str:
    """``message`` without its leading ``key: `` (kept when the message names a part of ``key``)."""
    return message[len(key) + 2:] if message.startswith(f"{key}: ") else message


def _is_text(tp: Any) -> bool:
    """True for ``str`` and a ``Literal`` of strings: fields whose override is taken as written."""
    if tp is str:
        return True
    return typing.get_origin(tp) is Literal and all(isinstance(a, str) for a in typing.get_args(tp))


def apply_overrides(cls: type, data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Apply ``key.sub=value`` overrides to nested data.

    The value of a ``str`` (or string ``Literal``) field is the text as written, so ``train.output_dir=off``
    and ``=2024-01-01`` stay strings (YAML 1.1 would read a bool and a date). Other values are parsed as YAML
    scalars or flow lists (``train.lr=1e-3``, ``train.betas=[0.9, 0.99]``).

    Raises:
        ConfigError: an override without ``=``, with an unknown key, or with a value that is not YAML or not of
            the key's type (``override train.steps=abc: expected int, got str 'abc'``).
    """
    out = _merge({}, data)
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"override {item!r}: expected KEY=VALUE, e.g. train.lr=1e-3")
        tp = _schema_type(cls, key)
        try:
            value = text.strip() if _is_text(tp) or not text.strip() else yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise ConfigError(f"override {key}: value {text!r} is not a YAML scalar") from e
        try:
            _convert(value, tp, key)  # type errors name the override, not the file it overrides
        except ConfigError as e:
            raise ConfigError(f"override {item.strip()}: {_strip_key(str(e), key)}") from e
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            child = node.get(part)
            node[part] = dict(child) if isinstance(child, dict) else {}
            node = node[part]
        node[parts[-1]] = value
    return out


def renamed_keys(cls: type, data: Any, prefix: str = "") -> list[tuple[str, str]]:
    """``(old dotted key, new dotted key)`` of every key ``data`` sets that a section of ``cls`` renamed."""
    if not isinstance(data, Mapping):
        return []
    hints = typing.get_type_hints(cls)
    out = [(f"{prefix}.{k}" if prefix else str(k), new) for k in data
           if (new := _renamed(cls, str(k), prefix)) is not None]
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]) and f.name in data:
            out += renamed_keys(hints[f.name], data[f.name], f"{prefix}.{f.name}" if prefix else f.name)
    return out


def missing_keys(cls: type, data: Any, prefix: str = "") -> list[str]:
    """Dotted keys of ``cls`` (nested dataclasses included) that ``data`` does not set."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        if not isinstance(data, Mapping) or f.name not in data:
            out.append(key)
        elif dataclasses.is_dataclass(hints[f.name]) and isinstance(data[f.name], Mapping):
            out += missing_keys(hints[f.name], data[f.name], key)  # (a non-mapping is the type check's error)
    return out


def load_config(cls: type[T], path: str | Path, overrides: Sequence[str] = ()) -> T:
    """Read a YAML config (and its optional ``base:`` file), apply overrides, and check it against ``cls``.

    Args:
        cls: the frozen config dataclass of the task (its fields are sections, one of them ``train``).
        path: the YAML file. It may hold ``base: other.yaml`` (relative to itself); the base may not name
            another base. Keys of the file replace those of the base.
        overrides: ``dotted.key=value`` strings from the command line.

    Returns:
        The resolved, frozen config.

    Raises:
        ConfigError: unreadable file, a key of ``cls`` missing from the file (and its base), unknown key,
            wrong type or bad override; the message names the key.
    """
    path = Path(path)
    data = _read_yaml(path)
    base_name = data.pop(BASE_KEY, None)
    if base_name is not None:
        if not isinstance(base_name, str):
            raise ConfigError(f"{path}: {BASE_KEY}: expected a file name, got {_type_name(base_name)}")
        base_path = (path.parent / base_name).resolve()
        base = _read_yaml(base_path)
        if BASE_KEY in base:
            raise ConfigError(f"{base_path}: a base file may not name another base (one level only)")
        data = _merge(base, data)
    for old, new in renamed_keys(cls, data):  # before "missing key <new>", which would not say why
        raise ConfigError(f"{path}: {old}: renamed to {new}")
    missing = missing_keys(cls, data) if isinstance(data, Mapping) else []
    if missing:  # config files are complete: a default never decides silently what a run does
        raise ConfigError(f"{path}: missing key {missing[0]}" + (f" (and {len(missing) - 1} more)" if
                          len(missing) > 1 else "") + "; config files list every key (see configs/toy.yaml)")
    data = apply_overrides(cls, data, overrides)
    try:
        return config_from_dict(cls, data)
    except ConfigError as e:
        # a check of a value set by an override (e.g. train.steps=-1: "train.steps: must be >= 0") names the
        # override, the last one of that key; anything else is the file's
        message = str(e)
        for item in reversed(overrides):
            key = item.partition("=")[0].strip()
            if message.startswith((f"{key}:", f"{key}.", f"{key}[")):
                raise ConfigError(f"override {item.strip()}: {_strip_key(message, key)}") from e
        raise ConfigError(f"{path}: {message}") from e
