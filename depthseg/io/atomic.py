"""Atomic file writes: a reader never sees a half-written file.

Each writer puts the bytes in a temporary file in the destination's folder and renames it into place
(``os.replace`` is atomic on POSIX and Windows when both names are on one file system).
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import cv2
import numpy as np

from depthseg.errors import DepthsegError


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _read_umask()  # read once: os.umask is process-wide, setting it later could race with other threads


def atomic_write_bytes(path: str | Path, data: bytes | Callable[[BinaryIO], object]) -> Path:
    """Write ``data`` to ``path`` atomically, creating the parent folder.

    ``data`` is the bytes, or a function that writes them to the open temporary file (a serialiser that
    streams, such as ``torch.save``). After the rename the folder is fsynced too, so the new name survives a crash.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp makes 0600 files; give the permissions open() would
        with os.fdopen(fd, "wb") as f:
            data(f) if callable(data) else f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as indented JSON (with a final newline) to ``path`` atomically."""
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def atomic_create_json(path: str | Path, obj: Any) -> bool:
    """Write ``obj`` as JSON to ``path`` only if nothing is there yet, atomically: the complete temporary file is
    hard-linked into place, which fails if another process created ``path`` first.

    Returns:
        True if this call created the file, False if it existed (it is left as it was).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)
        with os.fdopen(fd, "wb") as f:
            f.write((json.dumps(obj, indent=2) + "\n").encode("utf-8"))
            f.flush()
            os.fsync(f.fileno())
        try:
            os.link(tmp, path)
        except FileExistsError:
            return False
        except OSError:  # a file system without hard links: a rename, checked first (a narrow race remains)
            if path.exists():
                return False
            os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)
    fsync_dir(path.parent)
    return True


def atomic_write_png(path: str | Path, image: np.ndarray) -> Path:
    """Encode ``image`` as PNG (uint8 or uint16; 1, 3 or 4 channels, BGR order) and write it atomically."""
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise DepthsegError(f"{path}: OpenCV could not encode a {image.dtype} array of shape {image.shape} as PNG")
    return atomic_write_bytes(path, buf.tobytes())


def fsync_dir(folder: str | Path) -> None:
    """fsync a folder, making a rename inside it durable (a no-op where folders cannot be opened, e.g. Windows)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
