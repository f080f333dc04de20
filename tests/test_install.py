"""A non-editable install carries the shipped configs: the wheel holds ``depthseg/_configs/*.yaml`` (the top-level
``configs/``), and after ``pip install --no-deps .`` into a fresh virtual environment ``depthseg demo --quick`` runs
from another folder (the demo and ``depthseg run`` found the configs at ``parents[2] / "configs"``, outside an
installed package). The install and the demo are the suite's one quick demo (:mod:`tests.quick_demo`), whose outputs
``test_demo`` checks.
"""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from depthseg.configs import configs_dir, shipped_config
from depthseg.errors import DepthsegError

from .conftest import REPO
from .quick_demo import CAN_INSTALL, NO_INSTALL_REASON, offline_env, source_copy

SHIPPED = sorted(p.name for p in (REPO / "configs").glob("*.yaml"))
needs_pip = pytest.mark.skipif(not CAN_INSTALL, reason=NO_INSTALL_REASON)


def test_the_checkout_reads_its_own_configs_folder():
    assert SHIPPED and configs_dir() == (REPO / "configs").resolve()
    assert shipped_config("scadc_synth.yaml") == (REPO / "configs" / "scadc_synth.yaml").resolve()
    with pytest.raises(DepthsegError, match=r"no shipped config 'nope.yaml' \(shipped: adapnet_depth_cityscapes"):
        shipped_config("nope.yaml")


@needs_pip
def test_the_wheel_ships_every_config(tmp_path):
    src = source_copy(tmp_path / "src")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                    str(tmp_path / "wheel"), str(src)], check=True, env=offline_env(), capture_output=True)
    (wheel,) = (tmp_path / "wheel").glob("depthseg-*.whl")
    with zipfile.ZipFile(wheel) as z:
        shipped = sorted(Path(n).name for n in z.namelist() if n.startswith("depthseg/_configs/"))
        assert shipped == SHIPPED
        assert z.read("depthseg/_configs/kitti.yaml") == (REPO / "configs" / "kitti.yaml").read_bytes()


@pytest.mark.slow
@needs_pip
def test_a_non_editable_install_runs_the_quick_demo_from_another_folder(quick_demo):
    purelib = quick_demo.purelib
    where = subprocess.run([str(Path(quick_demo.argv[0]).parent / "python"), "-c",
                            "import depthseg.configs as c; print(c.__file__, c.configs_dir())"],
                           cwd=quick_demo.cwd, env=quick_demo.env, check=True, capture_output=True,
                           text=True).stdout.split()
    assert all(Path(p).is_relative_to(purelib / "depthseg") for p in where), where  # the installed copy
    assert "demo finished" in quick_demo.stdout and (quick_demo.out / "report.md").is_file()
    stages = json.loads((quick_demo.out / "demo.json").read_text())["stages"]
    configs = {Path(s[s.index("--config") + 1]) for s in stages if "--config" in s}
    assert configs and all(c.parent == purelib / "depthseg" / "_configs" for c in configs), configs
