"""README's ``depthseg depth --source`` examples work as written in bash and in zsh (zsh when installed).

Every such command of README.md, in code blocks and in inline code, is run through ``bash -c`` (with ``failglob``,
so that an unquoted ``?`` or ``*`` is an error as it is in zsh) and ``zsh -c``: the arguments the shell hands to
``depthseg`` must be the words as written (no glob, no ``&`` sending half the command to the background), and the
spec must parse to its source with every item kept. The commands whose inputs a tiny dataset gives cheaply (sgbm,
ipbasic, external maps) then run for real through each shell, in a folder holding that dataset under the names the
README uses.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from depthseg.depth.registry import build_source, parse_spec
from depthseg.io.depth_png import write_disparity_png

from .conftest import REPO
from .test_depth_cli import H, W, _dataset

SHELLS = ["bash"] + (["zsh"] if shutil.which("zsh") else [])
RUN_CHEAPLY = ("sgbm", "ipbasic", "external")
_ARGV = 'depthseg() { "$PY" -c "import json, sys; print(json.dumps(sys.argv[1:]))" "$@"; }'
_REAL = 'depthseg() { "$PY" -m depthseg "$@"; }'


def readme_depth_commands() -> list[str]:
    """``depthseg depth ... --source ...`` commands of README.md: code-block lines (continuations joined, ``&&``
    chains split) and inline code; a synopsis' optional ``[...]`` groups dropped."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    found = []
    for block in re.findall(r"^```[^\n]*\n(.*?)^```", text, re.S | re.M):
        for line in block.replace("\\\n", " ").splitlines():
            found += [part.strip() for part in line.split(" && ")]
    found += [" ".join(span.split()) for span in re.findall(r"`(depthseg depth [^`]*)`", text)]
    commands = [re.sub(r"\s*\[[^\]]*\]", "", c) for c in found if c.startswith("depthseg depth ") and "--source" in c]
    assert len(commands) >= 10, "README.md lost its depth --source examples"
    return list(dict.fromkeys(commands))


COMMANDS = readme_depth_commands()


def _options(words: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    p.add_argument("--source", required=True)
    p.add_argument("--source-arg", action="append", default=[])
    p.add_argument("--name")
    p.add_argument("--data", default="D")
    return p.parse_known_args(words)[0]


def _shell(shell: str, script: str, cwd: Path, failglob: bool = True) -> subprocess.CompletedProcess:
    flags = ["-O", "failglob"] if shell == "bash" and failglob else []
    env = {**os.environ, "PY": sys.executable, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    return subprocess.run([shell, *flags, "-c", script], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("shell", SHELLS)
@pytest.mark.parametrize("command", COMMANDS)
def test_the_shell_passes_the_command_unchanged_and_its_spec_parses(shell, command, tmp_path):
    run = _shell(shell, f"{_ARGV}\n{command}", tmp_path)
    assert run.returncode == 0 and run.stdout, f"{shell}: {run.stderr.strip()}"
    words = shlex.split(command, comments=True)[1:]
    assert [json.loads(line) for line in run.stdout.splitlines()] == [words], f"{shell} changed {command!r}"
    opts = _options(words[1:])
    extra = [*opts.source_arg, *([f"name={opts.name}"] if opts.name else [])]
    spec = parse_spec(opts.source, extra)
    name, _, items = opts.source.partition(":")
    assert spec.name == name and len(spec.params) == len([i for i in items.split(",") if i]) + len(extra)
    assert build_source(opts.source, extra).name  # a valid source with valid options, named without its inputs


def _workdir(root: Path) -> Path:
    """A folder holding the tiny dataset as ``kitti_rgbd`` and ``D``, and PSMNet-style disparity maps in
    ``psmnet_out``."""
    layout, _ = _dataset(root / "tmp")
    for name in ("kitti_rgbd", "D"):
        shutil.copytree(layout.root, root / name)
    for fid in ("a", "b"):
        write_disparity_png(root / "psmnet_out" / f"{fid}.png", np.full((H, W), 9.0, np.float32))
    return root


@pytest.mark.parametrize("shell", SHELLS)
def test_the_cheap_commands_run_for_real(shell, tmp_path):
    root = _workdir(tmp_path)
    ran = 0
    for command in COMMANDS:
        opts = _options(shlex.split(command, comments=True)[2:])
        spec = parse_spec(opts.source, opts.source_arg)
        folder = dict(spec.params).get("dir")
        if spec.name not in RUN_CHEAPLY or (folder and not (root / folder).is_dir()) or not (root / opts.data).is_dir():
            continue
        run = _shell(shell, f"{_REAL}\n{command}", root)
        assert run.returncode == 0, f"{shell}: {command}: {run.stderr.strip()[-500:]}"
        out = build_source(opts.source, [*opts.source_arg, *([f"name={opts.name}"] if opts.name else [])]).name
        assert (root / opts.data / "depth" / out / "a.png").is_file(), command
        ran += 1
    assert ran >= 5


def test_an_unquoted_old_spec_cut_by_the_shell_writes_no_maps(tmp_path):
    """Unquoted, bash (default options) runs ``... --source sgbm?num_disparities=32`` in the background at ``&`` and
    drops ``fill=background``: that command is now refused (the old form), where it wrote maps of the wrong
    settings."""
    root = _workdir(tmp_path)
    run = _shell("bash", f"{_REAL}\ndepthseg depth --data D --source sgbm?num_disparities=32&fill=background; wait",
                 root, failglob=False)
    assert "the NAME?KEY=VALUE&... form is gone" in run.stderr and "write sgbm:num_disparities=32" in run.stderr
    assert not (root / "D" / "depth").exists()
