"""Stereo: the rendered pair is consistent with the dense ground truth, and OpenCV SGBM works on it."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from depthseg.depth.devkit import d1_all
from depthseg.depth.stereo import SGBMParams, compute_disparity, disparities_for_width, fill_background
from depthseg.geometry.disparity import depth_to_disparity
from depthseg.synth.scene import BUS, TRUCK
from depthseg.synth.world import SynthOptions, World


def _interpolate_invalid(pred: np.ndarray) -> np.ndarray:
    """KITTI devkit background interpolation of OpenCV's invalid (negative) disparities."""
    return fill_background(np.where(pred > 0, pred, 0).astype(np.float32))


def _d1_all(pred: np.ndarray, gt: np.ndarray) -> float:
    return d1_all(np.where(pred > 0, pred, 0), gt)


def _warp_right_to_left(right: np.ndarray, disparity: np.ndarray) -> np.ndarray:
    height, width = disparity.shape
    mx = (np.arange(width, dtype=np.float32)[None, :] - disparity).astype(np.float32)
    my = np.broadcast_to(np.arange(height, dtype=np.float32)[:, None], (height, width)).astype(np.float32)
    return cv2.remap(right, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


@pytest.mark.parametrize("seed", [0, 5])
def test_warping_the_right_image_with_the_ground_truth_gives_a_small_error(seed):
    world = World(SynthOptions(out=Path("unused"), size=(621, 188), seed=seed))
    scene = world.scene(1)
    left, right = world.cameras[2].render(scene, 0.3), world.cameras[3].render(scene, 0.3)
    calib = world.rig.calib
    disp = depth_to_disparity(left.depth, calib.focal, calib.baseline)
    # visible in both views: the right camera sees the same depth where the left pixel lands
    width = disp.shape[1]
    xr = np.round(np.arange(width)[None, :] - disp).astype(int)
    inside = (left.depth > 0) & (xr >= 0)
    rows = np.nonzero(inside)[0]
    seen = np.zeros_like(inside)
    seen[inside] = np.abs(right.depth[rows, xr[inside]] - left.depth[inside]) < 0.02 * left.depth[inside]
    seen = cv2.erode(seen.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)  # away from edges
    assert seen.mean() > 0.5
    grey_l = cv2.cvtColor(left.rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    grey_r = cv2.cvtColor(right.rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    good = np.abs(_warp_right_to_left(grey_r, disp) - grey_l)[seen].mean()
    off = np.abs(_warp_right_to_left(grey_r, disp + 4.0) - grey_l)[seen].mean()
    assert good < 3.0  # the pair is consistent with the ground truth
    assert off > 2.5 * good  # and textured: a 4 px wrong disparity shows


# Frames that once were SGBM's worst: an oncoming truck alongside (seed 0 drive 1 at 1.0 s, seed 6 drive 1 at
# 1.5 s) filled the first 128 columns, where the right camera sees nothing and SGBM gives no disparity, with
# disparities over 128 px (D1-all up to 13.5 %). Seed 1100332639 drive 1 at 0.9 s has an oncoming car passing
# (the worst of 120 drives' nearest passes, 10.8 %).
SGBM_FRAMES = ((0, 1, 0.5), (0, 1, 1.0), (0, 1, 1.5), (6, 1, 1.5), (1100332639, 1, 0.9))


def _sgbm(block: int, tuned: bool):
    kw = dict(minDisparity=0, numDisparities=128, blockSize=block, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    if tuned:  # the usual settings of OpenCV's KITTI baseline (grey images: cn = 1)
        return cv2.StereoSGBM_create(P1=8 * block * block, P2=32 * block * block, disp12MaxDiff=1,
                                     uniquenessRatio=10, speckleWindowSize=100, speckleRange=32, **kw)
    return cv2.StereoSGBM_create(P1=8 * 3 * block * block, P2=32 * 3 * block * block, **kw)  # else defaults


def test_sgbm_d1_all_under_15_percent():
    worlds = {}
    scores = {}
    matchers = {"tuned": _sgbm(3, True), "defaults": _sgbm(3, False),
                "depthseg": SGBMParams(num_disparities=128).matcher()}
    for seed, drive, t in SGBM_FRAMES:
        world = worlds.setdefault(seed, World(SynthOptions(out=Path("unused"), seed=seed)))  # full KITTI size
        scene = world.scene(drive)
        left, right = world.cameras[2].render(scene, t), world.cameras[3].render(scene, t)
        calib = world.rig.calib
        gt = depth_to_disparity(left.depth, calib.focal, calib.baseline)
        grey = [cv2.cvtColor(f.rgb, cv2.COLOR_RGB2GRAY) for f in (left, right)]
        for name, sgbm in matchers.items():
            pred = sgbm.compute(*grey).astype(np.float32) / 16.0
            filled = _d1_all(_interpolate_invalid(pred), gt)  # the KITTI devkit's way
            valid_only = _d1_all(pred, np.where(pred > 0, gt, 0))
            scores.setdefault(name, []).append((round(filled, 4), round(valid_only, 4)))
        # a control: SGBM on a pair whose right image is shifted 8 px fails badly
        if (seed, drive, t) == SGBM_FRAMES[0]:
            shifted = np.roll(grey[1], 8, axis=1)
            pred = matchers["defaults"].compute(grey[0], shifted).astype(np.float32) / 16.0
            assert _d1_all(_interpolate_invalid(pred), gt) > 0.5
    # margins below the 15 %: most of what is left is the first 128 columns, filled row-wise
    # "depthseg" is the project's own sgbm source (KITTI OCV-SGBM settings: P1 = 4 bs^2 on the grey image)
    for name, bound in (("tuned", 0.12), ("defaults", 0.13), ("depthseg", 0.12)):
        assert max(f for f, _ in scores[name]) < bound, scores
        assert max(v for _, v in scores[name]) < 0.05, scores


# Disparity of the nearest depth a stereo matcher with 128 disparities (at KITTI's focal length and baseline)
# still measures with some margin, metres.
NEAREST = 721.5377 * 0.5327 / 120


@pytest.mark.parametrize("seed,frames_per_drive", [(0, 20), (5, 20), (6, 20), (1, 60)])
def test_nothing_in_view_is_too_near_for_stereo_and_no_tall_vehicle_is_alongside(seed, frames_per_drive):
    """Every frame keeps its depths within 128 px of disparity, and no truck or bus sits in the first columns
    (which only the left camera sees) nearer than 5 m: an oncoming one meets the car only after the drive."""
    width = 310
    world = World(SynthOptions(out=Path("unused"), size=(width, 94), seed=seed, frames_per_drive=frames_per_drive))
    border = int(np.ceil(width * 128 / 1242))
    step = max(frames_per_drive // 10, 1)
    for drive in (1, 2, 3):
        scene = world.scene(drive)
        for k in range(0, frames_per_drive, step):
            frame = world.cameras[2].render(scene, k * 0.1)
            seen = frame.depth > 0
            assert frame.depth[seen].min() > NEAREST, (drive, k)
            tall = np.isin(frame.label[:, :border], (TRUCK, BUS)) & seen[:, :border]
            assert not tall.any() or frame.depth[:, :border][tall].min() > 5.0, (drive, k)


def test_sgbm_disparity_range_scales_with_the_image_width():
    assert disparities_for_width(1242) == 128  # KITTI's
    assert [disparities_for_width(w) for w in (621, 414, 310, 64)] == [64, 48, 32, 16]
    # at a third of KITTI's width the default range still reaches the nearest depth the world shows (3.2 m):
    # with 128 disparities the first 128 of 414 columns would have none
    world = World(SynthOptions(out=Path("unused"), size=(414, 125), seed=0))
    scene = world.scene(1)
    left, right = world.cameras[2].render(scene, 0.5), world.cameras[3].render(scene, 0.5)
    disp = compute_disparity(left.rgb, right.rgb)
    assert (disp[:, 48:64] > 0).mean() > 0.5
    assert (compute_disparity(left.rgb, right.rgb, SGBMParams(num_disparities=128))[:, 48:64] > 0).mean() == 0
    calib = world.rig.calib
    gt = depth_to_disparity(left.depth, calib.focal, calib.baseline)
    assert gt.max() < 48 and d1_all(disp, np.where(disp > 0, gt, 0)) < 0.1
