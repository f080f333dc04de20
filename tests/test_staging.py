"""Staged output folders: interrupted runs leave nothing behind, stale stages are cleared, --overwrite rules."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from depthseg.errors import DepthsegError
from depthseg.io.staging import StagedDir, host_name

from .conftest import REPO


def test_stale_stage_of_a_dead_process_is_removed_and_a_live_one_kept(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".out.tool-partial-{host_name()}-{dead.pid}"
    live = tmp_path / f".out.tool-partial-{host_name()}-{os.getppid()}"  # the test runner's parent is alive
    # on a shared file system: another node's stage, whose pid means nothing here, and a stage of the old naming
    other_node = tmp_path / f".out.tool-partial-{host_name()}x-{dead.pid}"
    legacy = tmp_path / f".out.tool-partial-{dead.pid}"
    for d in (stale, live, other_node, legacy):
        d.mkdir()
        (d / "half.bin").write_bytes(b"x")
    staged = StagedDir(tmp_path / "out", overwrite=False, marker="m.json", tool="tool")
    assert not stale.exists() and live.is_dir() and other_node.is_dir() and legacy.is_dir()
    assert staged.path.name == f".out.tool-partial-{host_name()}-{os.getpid()}"
    (staged.path / "m.json").write_text("{}")
    assert staged.publish() == []
    assert (tmp_path / "out" / "m.json").is_file() and not staged.path.exists()


def test_overwrite_needs_the_marker(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "thesis.tex").write_text("years of work")
    with pytest.raises(DepthsegError, match="not a tool output \\(no m.json\\); refusing to replace it"):
        StagedDir(out, overwrite=True, marker="m.json", tool="tool")
    with pytest.raises(DepthsegError, match="pass --overwrite"):
        StagedDir(out, overwrite=False, marker="m.json", tool="tool")
    assert (out / "thesis.tex").read_text() == "years of work"


def test_sigterm_during_synth_exits_143_and_leaves_no_stage(tmp_path):
    out = tmp_path / "world"
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "depthseg", "synth", "--out", str(out), "--drives", "3",
                             "--frames-per-drive", "40", "--size", "320x96"], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob(".world.synth-partial-*")) and time.monotonic() < deadline:
        time.sleep(0.1)  # wait until it is writing
    assert list(tmp_path.glob(".world.synth-partial-*")), "synth never started writing"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "depthseg synth: terminated (SIGTERM)" in err
    assert not out.exists() and not list(tmp_path.glob(".world.*"))
