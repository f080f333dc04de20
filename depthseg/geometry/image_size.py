"""Image sizes as the command line writes them: ``WIDTHxHEIGHT``, the way KITTI users write 1242x375.

Every ``--size`` (``synth``, ``demo``, ``export``) and every size of a demo preset is ``WIDTHxHEIGHT``; code turns
it into ``(height, width)`` where a tensor shape or a config's ``[H, W]`` list (``data.resize``, ``augment.crop``)
needs it, through :attr:`ImageSize.hw`, never by position.
"""

from __future__ import annotations

import re
from typing import NamedTuple

from depthseg.errors import DepthsegError

#: what every ``--size`` help says
SIZE_HELP = "WIDTHxHEIGHT, as KITTI's 1242x375"

_SIZE = re.compile(r"\s*(\d+)\s*[xX]\s*(\d+)\s*")


class ImageSize(NamedTuple):
    """An image size in pixels; ``str()`` gives ``WIDTHxHEIGHT``."""

    width: int
    height: int

    @property
    def hw(self) -> tuple[int, int]:
        """``(height, width)``, the order of tensor shapes and of the configs' ``[H, W]`` lists."""
        return self.height, self.width

    def __str__(self) -> str:
        return f"{self.width}x{self.height}"


def parse_size(text: str, what: str = "--size", minimum: int = 1, multiple: int = 1) -> ImageSize:
    """``"1242x375"`` -> ``ImageSize(width=1242, height=375)``.

    Raises:
        DepthsegError: not ``WIDTHxHEIGHT``, a side below ``minimum``, or not a multiple of ``multiple``.
    """
    m = _SIZE.fullmatch(text)
    size = ImageSize(int(m[1]), int(m[2])) if m else None
    if size is None or min(size) < minimum or size.width % multiple or size.height % multiple:
        rules = f"both at least {minimum}" + (f" and multiples of {multiple}" if multiple > 1 else "")
        raise DepthsegError(f"{what} {text!r}: expected WIDTHxHEIGHT with {rules}, e.g. 1242x375")
    return size
