"""Hole filling before encoding: IP-Basic, as the SSMA authors did.

Only the holes are filled: a pixel that has depth keeps it (IP-Basic's own blurs would otherwise smooth a stereo
map everywhere). The filling is IP-Basic ``fill_in_fast`` with extrapolation to the top of the image and the
Gaussian blur (the paper's setting), run on the map as it is; a map without holes is returned unchanged.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from depthseg.depth.ipbasic import fill_in_fast

FILL_METHODS = ("ipbasic", "none")
FillMethod = Literal["ipbasic", "none"]

#: IP-Basic's inversion depth, metres (its default); deeper pixels count as holes for the filling only.
FILL_MAX_DEPTH_M = 100.0


def fill_holes(depth: np.ndarray, method: FillMethod = "ipbasic") -> np.ndarray:
    """``[H, W] float32`` metres with every hole (0) filled where IP-Basic reaches (``method="none"``: as is).

    Args:
        depth: ``[H, W]`` metres, 0 = unknown.
    """
    if method not in FILL_METHODS:
        raise ValueError(f"fill must be one of {', '.join(FILL_METHODS)}, got {method!r}")
    z = np.asarray(depth, dtype=np.float32)
    holes = ~(z > 0)
    if method == "none" or not holes.any() or holes.all():
        return z
    filled = fill_in_fast(z, max_depth=FILL_MAX_DEPTH_M, extrapolate=True, blur_type="gaussian")
    return np.where(holes, filled, z)
