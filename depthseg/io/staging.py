"""Whole output folders built out of sight and published in one rename.

A tool that writes a folder (``match-raw``, ``synth``) builds it in a hidden sibling and renames it into place at
the end, so an interrupted run leaves nothing half-written, and an existing result is never replaced by accident:

* a non-empty output folder is refused unless the user passes ``--overwrite``;
* even then, only a folder this tool wrote (it holds the tool's marker file, e.g. ``manifest.json``) is replaced;
  any other folder is refused, since replacing it would delete someone's files;
* publishing without ``--overwrite`` renames only onto an absent or empty folder, so of two runs racing for one
  output the second fails instead of silently replacing the first.

A stage is named ``.<out>.<tool>-partial-<host>-<pid>``. A later run removes a stage whose process is gone, but only
a stage of its own host: on a shared file system a process id says nothing about another node's processes, so
another node's stage (live or not) is left alone.
"""

from __future__ import annotations

import glob
import os
import re
import shutil
import socket
from pathlib import Path

from depthseg.errors import DepthsegError


class StagedDir:
    """A folder staged beside ``out`` and published atomically.

    Args:
        out: the final folder.
        overwrite: replace an earlier output of the same tool.
        marker: a file name every output of the tool holds (identifies folders it may replace); None for a folder
            the caller owns (a sub-folder of its own output), which ``overwrite`` replaces whatever it holds.
        tool: the tool's name, for messages.

    Raises:
        DepthsegError: ``out`` is a file, or a non-empty folder without ``overwrite``, or (with ``overwrite``) a
            folder without the marker.
    """

    def __init__(self, out: str | Path, overwrite: bool, marker: str | None, tool: str) -> None:
        self.out, self.overwrite, self.marker, self.tool = Path(out), overwrite, marker, tool
        self._check_out()
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self._remove_stale()
        self.path = self.out.parent / f"{self._prefix('partial')}{host_name()}-{os.getpid()}"
        if self.path.exists():
            shutil.rmtree(self.path)
        self.path.mkdir()

    def _prefix(self, kind: str) -> str:
        return f".{self.out.name}.{self.tool}-{kind}-"

    def _remove_stale(self) -> None:
        """Remove staging folders of earlier runs on this host for this output whose process is gone (killed with
        SIGKILL): nobody can finish them. Stages of other hosts, and of the older host-less naming, are kept."""
        prefix = self._prefix("partial")
        for stage in self.out.parent.glob(f"{glob.escape(prefix)}*"):
            host, _, pid = stage.name[len(prefix):].rpartition("-")
            if host == host_name() and pid.isdigit() and not _process_alive(int(pid)):
                shutil.rmtree(stage, ignore_errors=True)

    def _check_out(self) -> None:
        out = self.out
        if out.exists() and not out.is_dir():
            raise DepthsegError(f"{out}: output path exists and is not a folder")
        if out.is_dir() and any(out.iterdir()):
            if not self.overwrite:
                raise DepthsegError(f"{out}: output folder exists and is not empty; pass --overwrite to replace it")
            if self.marker is not None and not (out / self.marker).is_file():
                raise DepthsegError(f"{out}: not a {self.tool} output (no {self.marker}); refusing to replace it "
                                    f"even with --overwrite")

    def publish(self) -> list[str]:
        """Move the staged folder to ``out``.

        Returns:
            the names of top-level entries of the replaced folder that the new one does not have (results of
            later stages, e.g. ``depth``), which are gone now; empty when nothing was replaced.
        """
        out = self.out
        if not self.overwrite or not out.exists():
            try:
                os.rename(self.path, out)  # onto an absent or empty folder only
            except OSError:
                self.discard()
                raise DepthsegError(f"{out}: another run wrote this folder while this one worked; nothing was "
                                    f"replaced") from None
            return []
        self._check_out()
        old = out.parent / f"{self._prefix('old')}{host_name()}-{os.getpid()}"
        os.replace(out, old)
        os.replace(self.path, out)
        lost = sorted(p.name for p in old.iterdir() if not (out / p.name).exists())
        shutil.rmtree(old)
        return lost

    def discard(self) -> None:
        """Remove the staged folder (after a failure or an interrupt)."""
        shutil.rmtree(self.path, ignore_errors=True)


def host_name() -> str:
    """This machine's name as it goes into a stage name (characters other than letters, digits, '.', '_' become
    '_'; never empty)."""
    return re.sub(r"[^A-Za-z0-9._]", "_", socket.gethostname()) or "localhost"


def _process_alive(pid: int) -> bool:
    if pid == os.getpid():
        return False  # a folder of this very process is from an earlier run whose pid was reused: stale
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's live process
    return True
