"""OpenCV SGBM against the synthetic world's dense ground truth, over random seeds, drives and frames.

usage: python bench/bench_synth_stereo.py [--seeds 20] [--per-seed 3] [--master 777] [--size 1242x375]
                                          [--disparities N] [--frames 20]

For each pair: D1-all (error over 3 px and 5 %) of SGBM with block sizes 3 and 5 in modes SGBM_3WAY and HH
(P1 = 8 bs^2, P2 = 32 bs^2, uniqueness 10, speckle 100/32, disp12MaxDiff 1, grey images) and of SGBM_3WAY
with OpenCV's defaults otherwise (P1 = 24 bs^2, P2 = 96 bs^2), of the shipped ``sgbm`` source (preFilterCap 63,
the KITTI OCV-SGBM entry's) and of the same with OpenCV's preFilterCap (15), scored three ways:
  filled: invalid pixels filled as the KITTI stereo devkit does (row gaps take the farther neighbour), all pixels;
  invalid_bad: invalid pixels count as errors (the first ``--disparities`` columns can never match);
  valid_only: only the pixels SGBM gives a disparity.
Prints every pair, then the median / 90th percentile / maximum of each (in %).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import _machine  # noqa: E402

from depthseg.cli.synth import parse_size  # noqa: E402
from depthseg.depth.devkit import fill_disparity  # noqa: E402
from depthseg.depth.stereo import SGBMParams, disparities_for_width  # noqa: E402
from depthseg.geometry.disparity import depth_to_disparity  # noqa: E402
from depthseg.synth.world import FRAME_PERIOD, SynthOptions, World  # noqa: E402


def interpolate_invalid(d: np.ndarray) -> np.ndarray:
    """KITTI stereo devkit background interpolation of OpenCV's invalid (negative) disparities."""
    return fill_disparity(np.where(d > 0, d, 0).astype(np.float32))


def _bad(d: np.ndarray, gt: np.ndarray) -> np.ndarray:
    err = np.abs(d - gt)
    return (err > 3) & (err > 0.05 * gt)


def matchers(disparities: int) -> dict[str, cv2.StereoSGBM]:
    out = {}
    for bs in (3, 5):
        for name, mode in (("3WAY", cv2.STEREO_SGBM_MODE_SGBM_3WAY), ("HH", cv2.STEREO_SGBM_MODE_HH)):
            out[f"bs{bs}_{name}"] = cv2.StereoSGBM_create(
                minDisparity=0, numDisparities=disparities, blockSize=bs, P1=8 * bs * bs, P2=32 * bs * bs,
                disp12MaxDiff=1, uniquenessRatio=10, speckleWindowSize=100, speckleRange=32, mode=mode)
    out["bs3_defaults"] = cv2.StereoSGBM_create(minDisparity=0, numDisparities=disparities, blockSize=3,
                                                P1=24 * 9, P2=96 * 9, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    out["depthseg_sgbm"] = SGBMParams(num_disparities=disparities).matcher()  # the shipped `sgbm` source
    out["sgbm_cap15"] = SGBMParams(num_disparities=disparities, pre_filter_cap=0).matcher()  # OpenCV's preFilterCap
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--per-seed", type=int, default=3, help="random (drive, frame) pairs of each seed")
    p.add_argument("--master", type=int, default=777, help="seed of the seed/drive/frame choice")
    p.add_argument("--size", default="1242x375")
    p.add_argument("--disparities", type=int, default=0,
                   help="SGBM's range (default: the sgbm source's, 128 at 1242 px wide, scaled with the width)")
    p.add_argument("--frames", type=int, default=20, help="frames per drive (default 20)")
    _machine.add_arguments(p)
    args = p.parse_args()
    _machine.start(args, "bench_synth_stereo", timed=False, note="D1-all accuracies: the load does not change them")
    rng = np.random.default_rng(args.master)
    sgbm = matchers(args.disparities or disparities_for_width(parse_size(args.size)[0]))
    scores: dict[str, list[tuple[float, float, float]]] = {k: [] for k in sgbm}
    for _ in range(args.seeds):
        seed = int(rng.integers(0, 2**31))
        world = World(SynthOptions(out=Path("unused"), seed=seed, size=parse_size(args.size),
                                   frames_per_drive=args.frames))
        for _ in range(args.per_seed):
            drive, k = int(rng.integers(1, 4)), int(rng.integers(0, args.frames))
            scene = world.scene(drive)
            left, right = (world.cameras[c].render(scene, k * FRAME_PERIOD) for c in (2, 3))
            calib = world.rig.calib
            gt = depth_to_disparity(left.depth, calib.focal, calib.baseline)
            m = gt > 0
            grey = [cv2.cvtColor(f.rgb, cv2.COLOR_RGB2GRAY) for f in (left, right)]
            line = [f"seed {seed} drive {drive} frame {k}:"]
            for name, matcher in sgbm.items():
                pred = matcher.compute(*grey).astype(np.float32) / 16.0
                valid = pred >= 0
                s = (float(_bad(interpolate_invalid(pred), gt)[m].mean()),
                     float((_bad(pred, gt) | ~valid)[m].mean()), float(_bad(pred, gt)[m & valid].mean()))
                scores[name].append(s)
                line.append(f"{name} " + "/".join(f"{100 * v:.1f}" for v in s))
            print(" ".join(line), flush=True)
    print(f"{len(scores['bs3_3WAY'])} pairs; D1-all %, median / p90 / max:")
    for name, v in scores.items():
        a = np.array(v) * 100
        cells = [f"{how} {np.median(a[:, i]):.1f} / {np.percentile(a[:, i], 90):.1f} / {a[:, i].max():.1f}"
                 for i, how in enumerate(("filled", "invalid_bad", "valid_only"))]
        print(f"  {name:13s} " + " | ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
