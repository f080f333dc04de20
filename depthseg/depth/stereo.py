"""``sgbm``: OpenCV semi-global block matching on the rectified colour pair, converted to metric depth.

Defaults follow the KITTI benchmark's "OCV-SGBM" entry: block size 3, P1 = 4 * bs^2, P2 = 32 * bs^2,
128 disparities, preFilterCap 63, uniqueness ratio 10, speckle window 100 with range 32, disp12MaxDiff 1. OpenCV's
own default preFilterCap (0, which the matcher takes as 15) is slightly better on our data (000046_10, 3-way: D1-all
4.2 % against 4.5 % the devkit's way; synthetic bench median 5.2 % against 5.3 %); ``pre_filter_cap=0`` selects it.
Two deliberate choices:

* **Grey input.** OpenCV sums the matching cost over channels, so on a 3-channel image the smoothness penalties
  must be multiplied by the channel count to mean the same thing (OpenCV's own suggestion is
  ``P1 = 8 * channels * bs^2``). We match on the grey image (one channel, P1 = 36, P2 = 288): on the real
  KITTI 2015 pair 000046_10 it is both better and faster than colour with P1 = 4 * 3 * bs^2
  (3-way, D1-all the stereo devkit's way: 4.5 % vs 6.2 %; 60 vs 95 ms on 2 cores). ``colour=1`` selects colour,
  with the penalties scaled by 3.
* **3-way mode by default.** The benchmark entry used the full 8-path mode (``mode=hh``); on 2 cores it takes
  about 300 to 400 ms a 1242x375 frame, above the 200 ms target, for about a point less D1-all
  (3.5 vs 4.5 % on 000046_10, the devkit's way). The 3-way mode (``mode=3way``) takes about 60 ms and meets both
  targets.
  ``mode=sgbm`` is OpenCV's 5-path single-pass mode.

The left-right consistency check is OpenCV's own: ``disp12MaxDiff = 1`` drops pixels whose left and right
disparities differ by more than one pixel. Speckle range is in pixels (OpenCV scales it by 16 internally).
Invalid pixels are 0. Optional hole filling (``fill=background``) is the KITTI stereo devkit's background
interpolation (:func:`depthseg.depth.devkit.fill_disparity`), so the map becomes dense the way the benchmark makes
submitted maps dense (a run of rows without any match, which the devkit leaves empty, stays 0).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

import cv2
import numpy as np

from depthseg.depth.frame import Frame
from depthseg.depth.source import DepthSource, Options, SourceSpec, option_suffix
from depthseg.errors import DepthsegError
from depthseg.geometry.disparity import disparity_to_depth

MODES = {
    "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    "hh": cv2.STEREO_SGBM_MODE_HH,  # full 8-path dynamic programming
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,  # 5 paths, single pass
}
FILLS = ("none", "background")


@dataclass(frozen=True)
class SGBMParams:
    """StereoSGBM settings (disparities in pixels).

    Attributes:
        num_disparities: search range, a positive multiple of 16, smaller than the image width; 0 (the
            default) scales it with the image width: 128 at KITTI's 1242 px, else ``128 * width / 1242`` rounded
            to a multiple of 16 (at least 16), so that a reduced image keeps KITTI's nearest measurable depth
            (about 3.2 m) instead of losing its first 128 columns (:func:`disparities_for_width`).
        block_size: odd matching block size.
        p1_factor: P1 = p1_factor * channels * block_size^2 (penalty of a 1-px disparity change).
        p2_factor: P2 = p2_factor * channels * block_size^2 (penalty of a larger change).
        pre_filter_cap: clip of the x-derivative prefilter (OpenCV's preFilterCap; 0 = OpenCV's 15).
        uniqueness_ratio: percent by which the best cost must beat the second best.
        speckle_window_size: largest speckle (pixels) that the speckle filter removes; 0 disables it.
        speckle_range: largest disparity variation within a connected component, pixels.
        disp12_max_diff: left-right consistency tolerance, pixels (negative disables the check).
        mode: ``"3way"``, ``"hh"`` (full 8-path) or ``"sgbm"`` (5-path).
        colour: match on the three colour channels instead of the grey image.
        fill: ``"none"`` or ``"background"`` (KITTI devkit hole interpolation).
    """

    num_disparities: int = 0
    block_size: int = 3
    p1_factor: int = 4
    p2_factor: int = 32
    pre_filter_cap: int = 63
    uniqueness_ratio: int = 10
    speckle_window_size: int = 100
    speckle_range: int = 32
    disp12_max_diff: int = 1
    mode: str = "3way"
    colour: bool = False
    fill: str = "none"

    def __post_init__(self) -> None:
        if self.num_disparities < 0 or self.num_disparities % 16:
            raise DepthsegError(f"sgbm: num_disparities must be 0 (scaled with the width) or a positive multiple "
                                f"of 16, got {self.num_disparities}")
        if self.block_size < 1 or self.block_size % 2 == 0:
            raise DepthsegError(f"sgbm: block_size must be odd and positive, got {self.block_size}")
        if self.mode not in MODES:
            raise DepthsegError(f"sgbm: mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if not 0 <= self.pre_filter_cap <= 63:
            raise DepthsegError(f"sgbm: pre_filter_cap must be in 0..63, got {self.pre_filter_cap}")
        if self.fill not in FILLS:
            raise DepthsegError(f"sgbm: fill must be one of {', '.join(FILLS)}, got {self.fill!r}")

    def matcher(self) -> cv2.StereoSGBM:
        """The configured OpenCV matcher."""
        cn = 3 if self.colour else 1
        area = cn * self.block_size**2
        return cv2.StereoSGBM_create(
            minDisparity=0, numDisparities=self.num_disparities, blockSize=self.block_size,
            P1=self.p1_factor * area, P2=self.p2_factor * area, disp12MaxDiff=self.disp12_max_diff,
            preFilterCap=self.pre_filter_cap,
            uniquenessRatio=self.uniqueness_ratio, speckleWindowSize=self.speckle_window_size,
            speckleRange=self.speckle_range, mode=MODES[self.mode])


KITTI_WIDTH = 1242
KITTI_DISPARITIES = 128


def disparities_for_width(width: int) -> int:
    """SGBM's disparity range for images ``width`` px wide: 128 at KITTI's 1242, else scaled with the width and
    rounded to a multiple of 16 (at least 16)."""
    if width == KITTI_WIDTH:
        return KITTI_DISPARITIES
    return max(16, int(round(KITTI_DISPARITIES * width / KITTI_WIDTH / 16)) * 16)


def compute_disparity(left: np.ndarray, right: np.ndarray, params: SGBMParams = SGBMParams()) -> np.ndarray:
    """SGBM disparity of the left image.

    Args:
        left: ``[H, W, 3] uint8`` RGB of the left camera.
        right: ``[H, W, 3] uint8`` RGB of the right camera (rectified with the left one).
        params: matcher settings.

    Returns:
        ``[H, W] float32`` disparity in pixels, 0 where the matcher found none (or after ``fill``, dense).
    """
    if left.shape != right.shape:
        raise DepthsegError(f"sgbm: left {left.shape} and right {right.shape} images differ in size")
    if params.num_disparities == 0:
        params = replace(params, num_disparities=disparities_for_width(left.shape[1]))
    if left.shape[1] <= params.num_disparities:
        raise DepthsegError(f"sgbm: image width {left.shape[1]} must exceed num_disparities "
                            f"{params.num_disparities}")
    if params.colour:
        a, b = cv2.cvtColor(left, cv2.COLOR_RGB2BGR), cv2.cvtColor(right, cv2.COLOR_RGB2BGR)
    else:
        a, b = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY), cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)
    raw = params.matcher().compute(a, b)  # int16, disparity * 16; invalid = (minDisparity - 1) * 16
    disp = raw.astype(np.float32) / np.float32(16.0)
    disp[raw <= 0] = 0.0
    if params.fill == "background":
        disp = fill_background(disp)
    return disp


def fill_background(disp: np.ndarray) -> np.ndarray:
    """The KITTI stereo devkit's hole filling, :func:`depthseg.depth.devkit.fill_disparity` (imported here only
    when a map is filled: it needs torch, which ``depthseg depth`` workers otherwise never load)."""
    from depthseg.depth.devkit import fill_disparity

    return fill_disparity(disp)


class SGBMSource(DepthSource):
    """``sgbm[:key=value,...]``: any :class:`SGBMParams` field as an option, e.g. ``sgbm:mode=hh,fill=background``."""

    kind = "sgbm"

    def __init__(self, params: SGBMParams = SGBMParams()) -> None:
        self.params = params

    @classmethod
    def from_spec(cls, spec: SourceSpec) -> SGBMSource:
        return cls(Options(spec).fill(SGBMParams, choices={"mode": tuple(MODES), "fill": FILLS}))

    @property
    def name(self) -> str:
        return "sgbm" + option_suffix(asdict(SGBMParams()), asdict(self.params))

    @property
    def needs_right_image(self) -> bool:
        return True

    def compute(self, frame: Frame) -> np.ndarray:
        disp = compute_disparity(frame.rgb_left, frame.rgb_right, self.params)
        return disparity_to_depth(disp, frame.focal, frame.baseline)

    def config(self) -> dict[str, Any]:
        return {"kind": self.kind, **asdict(self.params)}
