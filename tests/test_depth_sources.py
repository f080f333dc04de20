import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from depthseg.depth.devkit import d1_all, fill_disparity
from depthseg.depth.external import ExternalSource
from depthseg.depth.frame import Frame
from depthseg.depth.registry import SOURCES, build_source
from depthseg.depth.stereo import SGBMParams, SGBMSource, compute_disparity
from depthseg.errors import DepthsegError, KittiFormatError
from depthseg.geometry.disparity import depth_to_disparity, disparity_to_depth
from depthseg.io.depth_png import read_disparity_png, write_depth_png, write_disparity_png
from depthseg.io.images import read_rgb


def _frame(h=6, w=8, fid="000001_10", sparse=None):
    rgb = np.zeros((h, w, 3), np.uint8)
    K = np.array([[100.0, 0, w / 2], [0, 100.0, h / 2], [0, 0, 1]])
    return Frame(fid, rgb, rgb.copy(), sparse, K, 0.5, (w, h))


# the shared samples beside the checkout; DEPTHSEG_KITTI_SAMPLES points elsewhere (e.g. from a git worktree)
SAMPLES = Path(os.environ.get("DEPTHSEG_KITTI_SAMPLES",
                              Path(__file__).resolve().parents[1].parent / "shared" / "kitti_samples"))
STEREO = SAMPLES / "stereo2015" / "training"


@pytest.fixture(scope="module")
def pair():
    if not (STEREO / "disp_occ_0" / "000046_10.png").is_file():
        pytest.skip(f"real KITTI stereo 2015 pair not found under {STEREO}")
    root = STEREO
    return (read_rgb(root / "image_2/000046_10.png"), read_rgb(root / "image_3/000046_10.png"),
            read_disparity_png(root / "disp_occ_0/000046_10.png"))


@pytest.mark.parametrize("mode", ["3way", "hh"])
def test_sgbm_on_real_kitti_2015_pair(pair, mode):
    left, right, gt = pair
    disp = compute_disparity(left, right, SGBMParams(mode=mode))
    assert disp.shape == gt.shape and disp.dtype == np.float32
    d1 = d1_all(disp, gt)  # holes count as bad
    assert d1 < 0.15, f"D1-all {d1:.3f}"
    assert 0.7 < (disp > 0).mean() < 1.0  # left-right check and speckle filter leave holes
    if mode == "3way":
        dense = fill_disparity(disp)
        assert (dense > 0).all() and d1_all(dense, gt) < d1
        assert d1_all(dense, gt) < 0.06  # the stereo devkit's way: 4.5 % on this pair (3-way, preFilterCap 63)


def test_sgbm_colour_scales_penalties_by_channels():
    m1 = SGBMParams().matcher()
    m3 = SGBMParams(colour=True).matcher()
    assert (m1.getP1(), m1.getP2()) == (36, 288)
    assert (m3.getP1(), m3.getP2()) == (108, 864)


def test_disparity_to_depth_uses_calibration():
    d = np.array([[0.0, 10.0, 40.0]], np.float32)
    np.testing.assert_allclose(disparity_to_depth(d, 720.0, 0.54), [[0.0, 38.88, 9.72]], rtol=1e-6)
    z = np.array([[0.0, -1.0, 38.88, 9.72]], np.float32)
    np.testing.assert_allclose(depth_to_disparity(z, 720.0, 0.54), [[0.0, 0.0, 10.0, 40.0]], rtol=1e-6)


def test_sgbm_uses_the_kitti_ocv_sgbm_prefilter_cap():
    assert SGBMParams().matcher().getPreFilterCap() == 63  # the benchmark entry's; OpenCV's default is 0 (= 15)
    assert build_source("sgbm:pre_filter_cap=15").params.matcher().getPreFilterCap() == 15
    with pytest.raises(DepthsegError, match="pre_filter_cap must be in 0..63, got 64"):
        SGBMParams(pre_filter_cap=64)


def test_sgbm_fill_takes_the_farther_neighbour():
    d = np.array([[0, 5, 0, 0, 9, 0], [0, 0, 0, 0, 0, 0]], np.float32)
    out = fill_disparity(d)
    assert out[0].tolist() == [5, 5, 5, 5, 9, 9]
    assert out[1].tolist() == out[0].tolist()  # the empty row is filled down its columns


def test_registry_and_specs(tmp_path):
    assert {"sgbm", "ipbasic", "external"} <= set(SOURCES)
    with pytest.raises(DepthsegError,
                       match=r"unknown depth source 'psm'; valid: external, ipbasic, pick, psmnet, scadc, sgbm"):
        build_source("psm")
    s = build_source("sgbm:mode=hh,fill=background")
    assert isinstance(s, SGBMSource) and s.params.mode == "hh" and s.name == "sgbm-mode-hh-fill-background"
    assert build_source("sgbm").name == "sgbm"
    with pytest.raises(DepthsegError, match=r"unknown option\(s\) blocksize .*valid: num_disparities"):
        build_source("sgbm:blocksize=5")
    with pytest.raises(DepthsegError, match="mode='x' must be one of 3way, hh, sgbm"):
        build_source("sgbm:mode=x")
    with pytest.raises(DepthsegError, match="multiple of 16"):
        build_source("sgbm:num_disparities=20")
    (tmp_path / "psm net").mkdir()
    e = build_source(f"external:{tmp_path / 'psm net'},kind=disparity")
    assert isinstance(e, ExternalSource) and e.map_kind == "disparity" and e.name == "external-psm_net"
    assert build_source(f"external:{tmp_path / 'psm net'},name=psmnet").name == "psmnet"
    nope = build_source(f"external:{tmp_path / 'nope'}")  # named before the folder exists (run --plan)
    assert nope.name == "external-nope"
    with pytest.raises(DepthsegError, match="nope: external depth folder not found"):
        nope.bind(None)


def test_external_round_trip_depth_and_disparity(tmp_path):
    frame = _frame()
    depth = np.linspace(1, 60, 48, dtype=np.float32).reshape(6, 8)
    depth[0, 0] = 0
    write_depth_png(tmp_path / "maps" / "000001_10.png", depth)
    out = ExternalSource(tmp_path / "maps")(frame)
    np.testing.assert_allclose(out, depth, atol=0.5 / 256)
    assert out[0, 0] == 0
    disp = np.where(depth > 0, 100.0 * 0.5 / np.maximum(depth, 1e-6), 0).astype(np.float32)
    write_disparity_png(tmp_path / "disp_psm" / "000001_10.png", disp)
    for kind in ("disparity", "auto"):  # auto: the folder's name starts with "disp"
        back = ExternalSource(tmp_path / "disp_psm", kind=kind)(frame)
        np.testing.assert_allclose(back, depth, rtol=2e-2)
        assert back[0, 0] == 0
    assert ExternalSource(tmp_path / "maps", kind="auto").map_kind == "depth"


def test_external_missing_frame_and_8bit_and_size(tmp_path):
    (tmp_path / "maps").mkdir()
    src = ExternalSource(tmp_path / "maps")
    with pytest.raises(DepthsegError, match=r"maps/000001_10\.png: external depth map of frame 000001_10 not found"):
        src(_frame())
    cv2.imwrite(str(tmp_path / "maps" / "000001_10.png"), np.ones((6, 8), np.uint8))
    with pytest.raises(KittiFormatError, match="must be 16-bit"):
        src(_frame())
    write_depth_png(tmp_path / "maps" / "000001_10.png", np.ones((5, 8), np.float32))
    with pytest.raises(DepthsegError, match="size 8x5 differs"):
        src(_frame())


def test_ipbasic_adapter_completes_lidar():
    pytest.importorskip("depthseg.depth.ipbasic", reason="depthseg.depth.ipbasic not merged yet")
    h, w = 40, 60
    sparse = np.zeros((h, w), np.float32)
    sparse[20::4, ::3] = 12.0
    frame = _frame(h, w, sparse=sparse)
    before = sparse.copy()
    for spec in ("ipbasic", "ipbasic:method=multiscale", "ipbasic:extrapolate=0,blur=bilateral"):
        out = build_source(spec)(frame)
        assert out.shape == (h, w) and out.dtype == np.float32
        assert (out > 0).mean() > (sparse > 0).mean() * 3
        assert np.abs(out[out > 0] - 12.0).max() < 0.5
        np.testing.assert_array_equal(frame.sparse_depth, before)  # input untouched
    ms = build_source("ipbasic:method=multiscale")
    assert ms.name == "ipbasic-multiscale" and (ms.params.extrapolate, ms.params.blur) == (False, "bilateral")
    assert build_source("ipbasic:method=multiscale,extrapolate=1").name == "ipbasic-multiscale-extrapolate-true"
    fast = build_source("ipbasic")
    assert fast.name == "ipbasic" and (fast.params.extrapolate, fast.params.blur) == (True, "gaussian")
