"""A PNG's size and pixel format from its header alone (the first 33 bytes), for checks over many files that
need not decode them (``import-dc`` over KITTI Depth Completion's 86k frames)."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

from depthseg.errors import KittiFormatError

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}  # colour type -> channels (3 = palette)


@dataclass(frozen=True)
class PngHeader:
    """``size`` = ``(width, height)``; ``bit_depth`` per channel; ``channels`` (1 grey, 3 RGB, 4 RGBA, ...)."""

    size: tuple[int, int]
    bit_depth: int
    channels: int
    palette: bool = False


def read_png_header(path: str | Path) -> PngHeader:
    """Read the IHDR chunk.

    Raises:
        KittiFormatError: missing, shorter than a PNG header, or not a PNG.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(33)
    except FileNotFoundError:
        raise KittiFormatError(path, "file not found") from None
    except OSError as e:
        raise KittiFormatError(path, f"unreadable ({e.strerror})") from None
    if len(head) < 33 or not head.startswith(_SIGNATURE) or head[12:16] != b"IHDR":
        raise KittiFormatError(path, "not a PNG (no PNG signature and header)" if head else "empty file (0 bytes)")
    width, height, bit_depth, colour = struct.unpack(">IIBB", head[16:26])
    if width == 0 or height == 0 or colour not in _CHANNELS:
        raise KittiFormatError(path, f"PNG header is invalid ({width}x{height}, colour type {colour})")
    return PngHeader((width, height), bit_depth, _CHANNELS[colour], palette=colour == 3)


def check_depth_png(path: str | Path, size: tuple[int, int] | None = None) -> PngHeader:
    """A KITTI depth PNG by its header: 16-bit, one channel, and ``size`` when given.

    Raises:
        KittiFormatError: naming the file and what is wrong.
    """
    h = read_png_header(path)
    if h.bit_depth != 16 or h.channels != 1 or h.palette:
        raise KittiFormatError(path, f"depth PNG must be 16-bit with one channel, got {h.bit_depth}-bit with "
                                     f"{h.channels} channel(s)")
    if size is not None and h.size != tuple(size):
        raise KittiFormatError(path, f"size {h.size} differs from the image's {tuple(size)}")
    return h


def check_rgb_png(path: str | Path, size: tuple[int, int] | None = None) -> PngHeader:
    """A colour image by its header: 8-bit RGB (or grey/RGBA, which the readers convert), ``size`` when given."""
    h = read_png_header(path)
    if h.bit_depth != 8:
        raise KittiFormatError(path, f"colour image must be 8-bit, got {h.bit_depth}-bit")
    if size is not None and h.size != tuple(size):
        raise KittiFormatError(path, f"size {h.size} differs from {tuple(size)}")
    return h
