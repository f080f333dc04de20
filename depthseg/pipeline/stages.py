"""A pipeline of ``depthseg`` commands that a rerun continues: finished stages are skipped, an interrupted
training resumes, and a stage whose command or inputs changed runs again together with everything after it.

Each stage is one ``depthseg`` command line. Its record, ``<state>/<name>.json`` (:class:`StageRecord`), holds the
stage's key (a hash of its command line, of the config it resolves to, see :data:`Resolver`, of the code that runs
it, see :func:`code_fingerprint`, and of the keys of the stages it reads from), its status (``running`` or
``done``), its seconds and the exit status. A stage is skipped when its record says ``done`` with the same key.
Otherwise its outputs are removed first, except for an interrupted stage with the same key whose command continues
by itself (a training stage with ``--resume auto``, a depth stage that keeps the maps it already wrote).

The pipeline knows no command: the command line passes in how a command's config resolves (the key) and how a
stage runs (:data:`Runner`; :mod:`depthseg.cli.runners`: trainings in their own process, the rest in-process).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shlex
import shutil
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_json


@dataclasses.dataclass(frozen=True)
class Stage:
    """One step of a pipeline.

    Attributes:
        name: short unique name (``train-scadc``); also the record's file name.
        argv: the ``depthseg`` command line, without the program name.
        outputs: files or folders the stage writes; removed before a rerun with changed inputs.
        after: names of earlier stages whose outputs this one reads (their keys enter this stage's key).
        continues: an interrupted run with the same key continues by itself (no cleaning first).
        training: a training command: ``--resume auto`` is added, and the CLI's runner gives it its own process.
        what: one line for the user.
    """

    name: str
    argv: tuple[str, ...]
    outputs: tuple[Path, ...] = ()
    after: tuple[str, ...] = ()
    continues: bool = False
    training: bool = False
    what: str = ""

    def command(self) -> list[str]:
        return [*self.argv, "--resume", "auto"] if self.training else list(self.argv)


class StageFailedError(DepthsegError):
    """A stage ended with a non-zero exit status; :attr:`status` is it (130/143 for an interruption)."""

    def __init__(self, stage: Stage, status: int) -> None:
        kind = {130: "was interrupted", 143: "was terminated"}.get(status, f"failed with exit status {status}")
        super().__init__(f"stage {stage.name} (depthseg {stage.argv[0]}) {kind}; run the same command again to "
                         f"continue")
        self.status = status


@dataclasses.dataclass
class StageResult:
    name: str
    seconds: float
    skipped: bool


PACKAGES = ("depthseg", "scadc", "ssma")


def _package_roots() -> dict[str, Path]:
    import importlib.util

    roots = {}
    for package in PACKAGES:
        spec = importlib.util.find_spec(package)
        if spec is not None and spec.submodule_search_locations:
            roots[package] = Path(next(iter(spec.submodule_search_locations)))
    return roots


def code_fingerprint(roots: dict[str, Path] | None = None) -> str:
    """A hash of the Python source of the packages the stages run (``depthseg``, ``scadc``, ``ssma``, or
    ``roots``: name -> folder): results made by other code are not reused."""
    digest = hashlib.sha256()
    for package, root in (roots if roots is not None else _package_roots()).items():
        for path in sorted(root.rglob("*.py")):
            digest.update(f"{package}/{path.relative_to(root).as_posix()}\0".encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


#: Runs one stage's command line (without the program name); returns its exit status.
Runner = Callable[[Stage, list[str]], int]
#: The config a command line runs with (after its config file's ``base:`` and the overrides), as plain data; None
#: for a command without one. It enters the stage's key, so an edit of a base file reruns every stage that
#: inherits it, and an edit that changes nothing (a comment) reruns none.
Resolver = Callable[[Sequence[str]], Mapping[str, Any] | None]


def stage_keys(stages: Sequence[Stage], resolve: Resolver, salt: str = "") -> dict[str, str]:
    """Each stage's key: a hash of ``salt`` (the code's fingerprint), its command, the config it resolves to and the
    keys of the stages it reads from."""
    keys: dict[str, str] = {}
    for s in stages:
        unknown = [a for a in s.after if a not in keys]
        if unknown:
            raise ValueError(f"stage {s.name} reads from {unknown}, which do not come before it")
        if s.name in keys:
            raise ValueError(f"two stages named {s.name}")
        blob = json.dumps([salt, s.argv, resolve(s.argv), [keys[a] for a in s.after]], sort_keys=True)
        keys[s.name] = hashlib.sha256(blob.encode()).hexdigest()[:16]
    return keys


@dataclasses.dataclass(frozen=True)
class StageRecord:
    """``<state>/<stage>.json``: what the pipeline knows of a stage's last run.

    Attributes:
        stage: the stage's name. key: its key when it ran (see :func:`stage_keys`).
        status: ``running`` (started, or stopped before the end) or ``done``.
        seconds: how long it ran. exit_status: its command's exit status (None while running).
        command: the command line, ``depthseg`` first.
    """

    stage: str
    key: str
    status: Literal["running", "done"]
    seconds: float
    exit_status: int | None
    command: tuple[str, ...]

    @classmethod
    def read(cls, path: Path) -> StageRecord | None:
        """The record at ``path``; None when there is none or it is unreadable (cut short: the stage runs again)."""
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            return cls(stage=str(data["stage"]), key=str(data["key"]), status=data["status"],
                       seconds=float(data["seconds"]), exit_status=data["exit_status"],
                       command=tuple(data["command"]))
        except FileNotFoundError:
            return None
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError):
            return None

    def write(self, path: Path) -> None:
        atomic_write_json(path, {**dataclasses.asdict(self), "command": list(self.command)})


class Pipeline:
    """Stages with their records under ``state_dir``.

    Args:
        stages: in order; ``after`` names only earlier stages.
        state_dir: where the stage records live.
        label: prefix of the printed stage lines (``demo``, ``run``).
        resolve: a command line's config (:data:`Resolver`; the CLI's :func:`depthseg.cli.resolved_config`).
        salt: enters every key; default :func:`code_fingerprint` (after a code change every stage runs again).
    """

    def __init__(self, stages: Sequence[Stage], state_dir: Path, label: str, resolve: Resolver,
                 salt: str | None = None) -> None:
        self.stages, self.state_dir, self.label = list(stages), Path(state_dir), label
        self.keys = stage_keys(self.stages, resolve, code_fingerprint() if salt is None else salt)

    def record_path(self, stage: Stage) -> Path:
        return self.state_dir / f"{stage.name}.json"

    def record(self, stage: Stage) -> StageRecord | None:
        return StageRecord.read(self.record_path(stage))

    def is_done(self, stage: Stage) -> bool:
        rec = self.record(stage)
        return rec is not None and rec.status == "done" and rec.key == self.keys[stage.name]

    def plan(self) -> list[tuple[Stage, str]]:
        """What a run would do with each stage: ``skip``, ``continue`` or ``run``. A stage after one that runs
        with changed inputs runs too, since its key changed with its input's."""
        out = []
        for s in self.stages:
            rec = self.record(s)
            if self.is_done(s):
                out.append((s, "skip"))
            elif rec is not None and rec.key == self.keys[s.name] and s.continues:
                out.append((s, "continue"))
            else:
                out.append((s, "run"))
        return out

    def run(self, runner: Runner) -> list[StageResult]:
        """Run what is not done, each stage through ``runner``. Raises :class:`StageFailedError` on the first stage
        that fails."""
        self.state_dir.mkdir(parents=True, exist_ok=True)
        results = []
        n = len(self.stages)
        for i, (stage, action) in enumerate(self.plan(), start=1):
            head = f"[{self.label} {i}/{n}] {stage.name}"
            if action == "skip":
                seconds = self.record(stage).seconds
                print(f"\n{head}: done earlier ({seconds:.1f} s), skipped", flush=True)
                results.append(StageResult(stage.name, seconds, True))
                continue
            if action == "run":
                self._clean(stage)
            argv = stage.command()
            verb = "continuing" if action == "continue" else "running"
            print(f"\n{head}: {stage.what + '; ' if stage.what else ''}{verb} depthseg {shlex.join(argv)}",
                  flush=True)
            t0 = time.perf_counter()
            self._write(stage, "running", 0.0, None)
            status = runner(stage, argv)
            seconds = time.perf_counter() - t0
            if status != 0:
                self._write(stage, "running", seconds, status)
                raise StageFailedError(stage, status)
            self._write(stage, "done", seconds, 0)
            print(f"{head}: {seconds:.1f} s", flush=True)
            results.append(StageResult(stage.name, seconds, False))
        return results

    def _clean(self, stage: Stage) -> None:
        for path in stage.outputs:
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            elif path.exists() or path.is_symlink():
                path.unlink()

    def _write(self, stage: Stage, status: Literal["running", "done"], seconds: float, exit_status: int | None) -> None:
        StageRecord(stage.name, self.keys[stage.name], status, round(seconds, 3), exit_status,
                    ("depthseg", *stage.command())).write(self.record_path(stage))

    def seconds(self) -> dict[str, float]:
        """Seconds each finished stage took (from the records, so a resumed run reports every stage)."""
        records = {s.name: self.record(s) for s in self.stages}
        return {name: rec.seconds if rec is not None else 0.0 for name, rec in records.items()}
