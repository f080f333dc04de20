"""A non-editable install carries the shipped configs: the wheel holds ``depthseg/_configs/*.yaml`` (the top-level
``configs/``), and after ``pip install --no-deps .`` into a fresh virtual environment ``depthseg demo --quick`` runs
from another folder (the demo and ``depthseg run`` found the configs at ``parents[2] / "configs"``, outside an
installed package).

The fresh environment sees the test interpreter's packages (torch and the rest) through a ``.pth`` line naming its
site-packages, so nothing is downloaded: pip runs offline (``--no-index``, ``--no-build-isolation``). A ``.pth`` line
adds the folder to ``sys.path`` without running the ``.pth`` files in it, so an editable install of depthseg there
stays out of the way: the installed copy is the one imported.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from depthseg.configs import configs_dir, shipped_config
from depthseg.errors import DepthsegError

from .conftest import REPO

SOURCE = ("pyproject.toml", "README.md", "depthseg", "scadc", "ssma", "configs")
SHIPPED = sorted(p.name for p in (REPO / "configs").glob("*.yaml"))
needs_pip = pytest.mark.skipif(importlib.util.find_spec("pip") is None or importlib.util.find_spec("setuptools")
                               is None, reason="pip and setuptools are needed to build and install offline")


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    return {**env, "PIP_NO_INDEX": "1", "PIP_DISABLE_PIP_VERSION_CHECK": "1", "OMP_NUM_THREADS": "1"}


def _source_copy(dst: Path) -> Path:
    """The package's source (what ``pip install .`` reads), copied so that the build leaves the checkout alone."""
    dst.mkdir()
    for name in SOURCE:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, dst / name, symlinks=True, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy2(src, dst / name)
    return dst


def test_the_checkout_reads_its_own_configs_folder():
    assert SHIPPED and configs_dir() == (REPO / "configs").resolve()
    assert shipped_config("scadc_synth.yaml") == (REPO / "configs" / "scadc_synth.yaml").resolve()
    with pytest.raises(DepthsegError, match=r"no shipped config 'nope.yaml' \(shipped: adapnet_depth_cityscapes"):
        shipped_config("nope.yaml")


@needs_pip
def test_the_wheel_ships_every_config(tmp_path):
    src = _source_copy(tmp_path / "src")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                    str(tmp_path / "wheel"), str(src)], check=True, env=_env(), capture_output=True)
    (wheel,) = (tmp_path / "wheel").glob("depthseg-*.whl")
    with zipfile.ZipFile(wheel) as z:
        shipped = sorted(Path(n).name for n in z.namelist() if n.startswith("depthseg/_configs/"))
        assert shipped == SHIPPED
        assert z.read("depthseg/_configs/kitti.yaml") == (REPO / "configs" / "kitti.yaml").read_bytes()


@pytest.mark.slow
@needs_pip
def test_a_non_editable_install_runs_the_quick_demo_from_another_folder(tmp_path):
    src = _source_copy(tmp_path / "src")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    purelib = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                  check=True, capture_output=True, text=True).stdout.strip())
    (purelib / "dev_packages.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([str(python), "-m", "pip", "install", "--no-deps", "--no-build-isolation", "-q", str(src)],
                   check=True, env=_env(), capture_output=True)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = subprocess.run([str(python), "-c", "import depthseg.configs as c; print(c.__file__, c.configs_dir())"],
                           cwd=elsewhere, env=_env(), check=True, capture_output=True, text=True).stdout.split()
    assert all(Path(p).is_relative_to(purelib / "depthseg") for p in where), where  # the installed copy
    run = subprocess.run([str(venv / "bin" / "depthseg"), "demo", "--quick", "--out", "demo", "--workers", "1"],
                         cwd=elsewhere, env=_env(), capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "demo finished" in run.stdout and (elsewhere / "demo" / "report.md").is_file()
    stages = json.loads((elsewhere / "demo" / "demo.json").read_text())["stages"]
    configs = {Path(s[s.index("--config") + 1]) for s in stages if "--config" in s}
    assert configs and all(c.parent == purelib / "depthseg" / "_configs" for c in configs), configs
