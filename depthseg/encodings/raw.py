"""``depth``: one channel, metres scaled (``z / scale``), the grey-scale depth input of the SSMA paper.

A model on it takes ``in_channels=1`` (its first convolution adapted: ``ssma.adapnet_pp(in_channels=1)``).
A pixel without depth is 0.
"""

from __future__ import annotations

import numpy as np

#: metres per unit: KITTI's 0..80 m become 0..4.
DEPTH_SCALE_M = 20.0


def scaled_depth(depth: np.ndarray, scale: float = DEPTH_SCALE_M) -> np.ndarray:
    """``[H, W] float32`` ``depth / scale`` (0 stays 0)."""
    if scale <= 0:
        raise ValueError(f"depth scale must be > 0, got {scale}")
    z = np.asarray(depth, dtype=np.float32)
    return np.where(z > 0, z / np.float32(scale), np.float32(0))
