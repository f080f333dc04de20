"""``ipbasic``: classical lidar completion (IP-Basic, Ku et al., CRV 2018) as a depth source.

The algorithm lives in :mod:`depthseg.depth.ipbasic`; this adapter imports it when the source is built.
Each method starts from the original's preset (``depth_completion.py`` of the official code):

* ``method=fast`` (default): ``fill_in_fast`` with extrapolation and Gaussian blur, the paper's KITTI result.
* ``method=multiscale``: ``fill_in_multiscale`` without extrapolation, bilateral blur.

Options ``extrapolate=0|1``, ``blur=gaussian|bilateral`` and ``max_depth=<metres>`` override the preset. The output
folder is ``ipbasic`` or ``ipbasic-multiscale``, plus ``-<option>-<value>`` for each override.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from depthseg.depth.frame import Frame
from depthseg.depth.source import DepthSource, Options, SourceSpec, option_suffix, parse_bool
from depthseg.errors import DepthsegError

METHODS = ("fast", "multiscale")
BLURS = ("gaussian", "bilateral")
PRESETS = {"fast": {"extrapolate": True, "blur": "gaussian"},
           "multiscale": {"extrapolate": False, "blur": "bilateral"}}


@dataclass(frozen=True)
class IPBasicParams:
    """IP-Basic settings.

    Attributes:
        method: ``"fast"`` (``fill_in_fast``) or ``"multiscale"`` (``fill_in_multiscale``).
        extrapolate: extend the top-most value of each column to the image top and fill large holes.
        blur: ``"gaussian"`` or ``"bilateral"``, the last smoothing step.
        max_depth: metres; IP-Basic inverts depth as ``max_depth - depth`` while dilating.
    """

    method: str = "fast"
    extrapolate: bool = True
    blur: str = "gaussian"
    max_depth: float = 100.0


def _functions():
    try:
        from depthseg.depth.ipbasic import fill_in_fast, fill_in_multiscale
    except ImportError as e:
        raise DepthsegError(f"source ipbasic needs depthseg.depth.ipbasic, which cannot be imported ({e})") from None
    return fill_in_fast, fill_in_multiscale


class IPBasicSource(DepthSource):
    """Completion of the frame's sparse lidar (``velodyne_raw``)."""

    kind = "ipbasic"

    def __init__(self, params: IPBasicParams = IPBasicParams()) -> None:
        if params.method not in METHODS or params.blur not in BLURS:
            raise DepthsegError(f"ipbasic: bad method {params.method!r} or blur {params.blur!r}")
        _functions()  # fail at construction, not at the first frame
        self.params = params

    @classmethod
    def from_spec(cls, spec: SourceSpec) -> IPBasicSource:
        opts = Options(spec)
        method = opts.get("method", IPBasicParams.method, str, METHODS)
        d = IPBasicParams(method=method, **PRESETS[method])
        params = IPBasicParams(
            method=method,
            extrapolate=opts.get("extrapolate", d.extrapolate, parse_bool),
            blur=opts.get("blur", d.blur, str, BLURS),
            max_depth=opts.get("max_depth", d.max_depth, float),
        )
        opts.done()
        return cls(params)

    @property
    def name(self) -> str:
        p = self.params
        preset = IPBasicParams(method=p.method, **PRESETS[p.method])
        base = "ipbasic" if p.method == "fast" else "ipbasic-multiscale"
        return base + option_suffix(preset.__dict__, p.__dict__)

    @property
    def needs_lidar(self) -> bool:
        return True

    def compute(self, frame: Frame) -> np.ndarray:
        fill_in_fast, fill_in_multiscale = _functions()
        p = self.params
        sparse = frame.sparse_depth.astype(np.float32, copy=True)
        if p.method == "fast":
            out = fill_in_fast(sparse, max_depth=p.max_depth, extrapolate=p.extrapolate, blur_type=p.blur)
        else:
            out = fill_in_multiscale(sparse, max_depth=p.max_depth, extrapolate=p.extrapolate, blur_type=p.blur)
        if isinstance(out, tuple):  # the original returns (depths, process_dict)
            out = out[0]
        return np.asarray(out, dtype=np.float32)

    def config(self) -> dict[str, Any]:
        return {"kind": self.kind, **self.params.__dict__}
