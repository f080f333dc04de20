"""A pipeline of ``depthseg`` commands that a rerun continues: finished stages are skipped, an interrupted
training resumes, and a stage whose command or inputs changed runs again together with everything after it.

Each stage is one ``depthseg`` command line. Its record, ``<state>/<name>.json``, holds the stage's key (a
hash of its command line, of the contents of the YAML configs it names, of the code that runs it, see
:func:`code_fingerprint`, and of the keys of the stages it reads from), its status (``running`` or ``done``),
its seconds and the exit status. A stage is skipped when its record says ``done`` with the same key. Otherwise
its outputs are removed first, except for an interrupted stage with the same key whose command continues by
itself (a training stage with ``--resume auto``, a depth stage that keeps the maps it already wrote).

Training stages can run under torchrun (``nproc_per_node > 1``, one subprocess); every other stage runs in this
process through :func:`depthseg.cli.main`, the same entry point a user types.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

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
        training: a training command: ``--resume auto`` is added, and it may run under torchrun.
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


def _config_digests(argv: Sequence[str]) -> list[str]:
    """The contents' hashes of the YAML files a command line names (``--config F``)."""
    out = []
    for arg in argv:
        if arg.endswith((".yaml", ".yml")) and Path(arg).is_file():
            out.append(hashlib.sha256(Path(arg).read_bytes()).hexdigest()[:16])
    return out


def stage_keys(stages: Sequence[Stage], salt: str = "") -> dict[str, str]:
    """Each stage's key: a hash of ``salt`` (the code's fingerprint), its command, the configs it names and the
    keys of the stages it reads from."""
    keys: dict[str, str] = {}
    for s in stages:
        unknown = [a for a in s.after if a not in keys]
        if unknown:
            raise ValueError(f"stage {s.name} reads from {unknown}, which do not come before it")
        if s.name in keys:
            raise ValueError(f"two stages named {s.name}")
        blob = json.dumps([salt, s.argv, _config_digests(s.argv), [keys[a] for a in s.after]])
        keys[s.name] = hashlib.sha256(blob.encode()).hexdigest()[:16]
    return keys


Runner = Callable[[Stage, list[str]], int]


def run_in_process(stage: Stage, argv: list[str]) -> int:  # noqa: ARG001
    from depthseg.cli import main

    try:
        return main(argv)
    except SystemExit as e:  # argparse rejected the command line (it printed why)
        return e.code if isinstance(e.code, int) else 2


def torchrun_runner(nproc_per_node: int) -> Runner:
    """Run training stages under ``torchrun --standalone`` with ``nproc_per_node`` processes, others in-process."""

    def run(stage: Stage, argv: list[str]) -> int:
        if not stage.training or nproc_per_node <= 1:
            return run_in_process(stage, argv)
        return subprocess.call(torchrun_command(argv, nproc_per_node))

    return run


def torchrun_command(argv: Sequence[str], nproc_per_node: int) -> list[str]:
    return [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc_per_node}",
            "-m", "depthseg", *argv]


class Pipeline:
    """Stages with their records under ``state_dir``.

    Args:
        stages: in order; ``after`` names only earlier stages.
        state_dir: where the stage records live.
        label: prefix of the printed stage lines (``demo``, ``run``).
        salt: enters every key; default :func:`code_fingerprint` (after a code change every stage runs again).
    """

    def __init__(self, stages: Sequence[Stage], state_dir: Path, label: str, salt: str | None = None) -> None:
        self.stages, self.state_dir, self.label = list(stages), Path(state_dir), label
        self.keys = stage_keys(self.stages, code_fingerprint() if salt is None else salt)

    def record_path(self, stage: Stage) -> Path:
        return self.state_dir / f"{stage.name}.json"

    def record(self, stage: Stage) -> dict | None:
        path = self.record_path(stage)
        if not path.is_file():
            return None
        try:
            return json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError:
            return None  # a record cut short: the stage runs again

    def is_done(self, stage: Stage) -> bool:
        rec = self.record(stage)
        return bool(rec) and rec.get("status") == "done" and rec.get("key") == self.keys[stage.name]

    def plan(self) -> list[tuple[Stage, str]]:
        """What a run would do with each stage: ``skip``, ``continue`` or ``run``. A stage after one that runs
        with changed inputs runs too, since its key changed with its input's."""
        out = []
        for s in self.stages:
            rec = self.record(s)
            if self.is_done(s):
                out.append((s, "skip"))
            elif rec and rec.get("key") == self.keys[s.name] and s.continues:
                out.append((s, "continue"))
            else:
                out.append((s, "run"))
        return out

    def run(self, runner: Runner = run_in_process) -> list[StageResult]:
        """Run what is not done. Raises :class:`StageFailedError` on the first stage that fails."""
        self.state_dir.mkdir(parents=True, exist_ok=True)
        results = []
        n = len(self.stages)
        for i, (stage, action) in enumerate(self.plan(), start=1):
            head = f"[{self.label} {i}/{n}] {stage.name}"
            if action == "skip":
                rec = self.record(stage) or {}
                print(f"\n{head}: done earlier ({rec.get('seconds', 0):.1f} s), skipped", flush=True)
                results.append(StageResult(stage.name, float(rec.get("seconds", 0.0)), True))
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

    def _write(self, stage: Stage, status: str, seconds: float, exit_status: int | None) -> None:
        atomic_write_json(self.record_path(stage), {
            "stage": stage.name, "key": self.keys[stage.name], "status": status, "seconds": round(seconds, 3),
            "exit_status": exit_status, "command": ["depthseg", *stage.command()]})

    def seconds(self) -> dict[str, float]:
        """Seconds each finished stage took (from the records, so a resumed run reports every stage)."""
        return {s.name: float((self.record(s) or {}).get("seconds", 0.0)) for s in self.stages}
