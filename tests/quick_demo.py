"""One ``depthseg demo --quick`` for the whole suite, run the way a user who installed the package runs it.

The quick demo is the suite's longest check (every stage of the chain, each training in its own process). Two
checks need it: that the chain's outputs are right (``test_demo``) and that a non-editable install carries what the
chain needs (``test_install``). Both use the one run of :func:`quick_demo_run`: the package is installed with
``pip install --no-deps .`` into a fresh virtual environment and the demo runs from another folder with that
environment's ``depthseg`` command. Where pip or setuptools are missing (nothing can be built offline) the demo runs
from the checkout instead (``python -m depthseg``) and the install checks skip with that reason.

The fresh environment sees the test interpreter's packages (torch and the rest) through a ``.pth`` line naming its
site-packages, so nothing is downloaded: pip runs offline (``--no-index``, ``--no-build-isolation``). A ``.pth`` line
adds the folder to ``sys.path`` without running the ``.pth`` files in it, so an editable install of depthseg there
stays out of the way: the installed copy is the one imported.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SOURCE = ("pyproject.toml", "README.md", "depthseg", "scadc", "ssma", "configs")
CAN_INSTALL = importlib.util.find_spec("pip") is not None and importlib.util.find_spec("setuptools") is not None
NO_INSTALL_REASON = "pip and setuptools are needed to build and install offline"


def offline_env() -> dict[str, str]:
    """This environment without PYTHONPATH (the installed copy must be the one imported), pip offline."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    return {**env, "PIP_NO_INDEX": "1", "PIP_DISABLE_PIP_VERSION_CHECK": "1", "OMP_NUM_THREADS": "1"}


def source_copy(dst: Path) -> Path:
    """The package's source (what ``pip install .`` reads), copied so that the build leaves the checkout alone."""
    dst.mkdir()
    for name in SOURCE:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, dst / name, symlinks=True, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy2(src, dst / name)
    return dst


@dataclasses.dataclass(frozen=True)
class QuickDemo:
    """The finished quick demo.

    Attributes:
        out: the demo folder. argv: the demo's command line (run it again from ``cwd`` with :meth:`again`).
        cwd: the folder it ran from. env: its environment. stdout: what its first run printed.
        purelib: the fresh environment's site-packages, holding the installed depthseg; None when the demo ran from
            the checkout (no pip or setuptools).
    """

    out: Path
    argv: tuple[str, ...]
    cwd: Path
    env: dict[str, str]
    stdout: str
    purelib: Path | None

    def again(self, *extra: str) -> subprocess.CompletedProcess:
        """Run the same demo command again (with ``extra`` arguments)."""
        return subprocess.run([*self.argv, *extra], cwd=self.cwd, env=self.env, capture_output=True, text=True)


def _install(tmp: Path) -> tuple[list[str], Path, dict[str, str]]:
    src = source_copy(tmp / "src")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    purelib = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                  check=True, capture_output=True, text=True).stdout.strip())
    (purelib / "dev_packages.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = offline_env()
    subprocess.run([str(python), "-m", "pip", "install", "--no-deps", "--no-build-isolation", "-q", str(src)],
                   check=True, env=env, capture_output=True)
    return [str(venv / "bin" / "depthseg")], purelib, env


def quick_demo_run(tmp: Path) -> QuickDemo:
    """Install the package (where it can be built offline) and run ``depthseg demo --quick`` from another folder."""
    elsewhere = tmp / "elsewhere"
    elsewhere.mkdir(parents=True)
    if CAN_INSTALL:
        command, purelib, env = _install(tmp)
    else:
        command, purelib = [sys.executable, "-m", "depthseg"], None
        env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    argv = (*command, "demo", "--quick", "--out", "demo", "--workers", "1")
    run = subprocess.run(argv, cwd=elsewhere, env=env, capture_output=True, text=True)
    assert run.returncode == 0, f"the quick demo failed:\n{run.stdout[-2000:]}\n{run.stderr[-3000:]}"
    return QuickDemo(elsewhere / "demo", argv, elsewhere, env, run.stdout, purelib)
