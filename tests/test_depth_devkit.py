"""The KITTI devkits' behaviour: hole filling (depth and stereo rules), D1, the 1216x352 crop."""

import subprocess
import sys

import numpy as np
import pytest
import torch

from depthseg.depth.devkit import d1_all, d1_counts, fill_depth, fill_disparity, kitti_crop, kitti_crop_box
from depthseg.errors import DepthsegError


def _reference_interpolate_background(x: np.ndarray) -> np.ndarray:
    """The devkits' interpolateBackground written as their loops read (0 = invalid): row gaps take the smaller
    bordering value, row ends the nearest one, then columns are extended to the top and the bottom only."""
    d = x.astype(np.float64).copy()
    H, W = d.shape
    for v in range(H):
        count = 0
        for u in range(W):
            if d[v, u] > 0:
                if count >= 1:
                    u1, u2 = u - count, u - 1
                    if u1 > 0 and u2 < W - 1:
                        d[v, u1:u2 + 1] = min(d[v, u1 - 1], d[v, u2 + 1])
                count = 0
            else:
                count += 1
        known = np.nonzero(d[v] > 0)[0]
        if known.size:
            d[v, : known[0]] = d[v, known[0]]
            d[v, known[-1] + 1:] = d[v, known[-1]]
    for u in range(W):
        known = np.nonzero(d[:, u] > 0)[0]
        if known.size:
            d[: known[0], u] = d[known[0], u]
            d[known[-1] + 1:, u] = d[known[-1], u]
    return d


@pytest.mark.parametrize("seed", range(4))
def test_fills_match_the_devkit_loops(seed):
    rng = np.random.default_rng(seed)
    H, W = 9, 13
    x = rng.uniform(1, 80, (H, W)) * (rng.random((H, W)) < rng.uniform(0.05, 0.6))
    x[rng.integers(1, H - 1)] = 0  # an empty row between others: the devkit leaves it empty
    ref = _reference_interpolate_background(x)
    np.testing.assert_allclose(fill_depth(x.astype(np.float32)), ref, rtol=1e-6)
    np.testing.assert_allclose(fill_disparity(x.astype(np.float32)), ref, rtol=1e-6)
    t = torch.from_numpy(np.stack([x, x[::-1]]).astype(np.float32))  # a batch, on tensors
    out = fill_depth(t)
    assert isinstance(out, torch.Tensor) and out.shape == t.shape
    np.testing.assert_allclose(out[1].numpy(), _reference_interpolate_background(x[::-1]), rtol=1e-6)


def test_interior_column_gaps_stay_empty_as_in_the_devkit():
    d = np.array([[5, 0, 9], [0, 0, 0], [7, 0, 0], [0, 0, 0]], np.float32)
    out = fill_disparity(d)
    assert out[0].tolist() == [5, 5, 9] and out[2].tolist() == [7, 7, 7]
    assert out[1].tolist() == [0, 0, 0]  # between two filled rows: left empty (the old fill filled it)
    assert out[3].tolist() == [7, 7, 7]  # below the last row with an estimate: extended down
    assert d[0, 1] == 0  # the input is not modified
    assert (fill_depth(np.zeros((2, 3), np.float32)) == 0).all()


def test_depth_rule_takes_the_nearer_and_stereo_rule_the_farther_neighbour():
    depth = np.array([[10.0, 0.0, 0.0, 20.0]], np.float32)
    assert fill_depth(depth)[0].tolist() == [10, 10, 10, 20]  # depth devkit: min depth = nearer
    f, B = 100.0, 0.5
    disp = np.where(depth > 0, f * B / np.where(depth > 0, depth, 1), 0).astype(np.float32)  # 5 px, 2.5 px
    assert fill_disparity(disp)[0].tolist() == [5, 2.5, 2.5, 2.5]  # stereo devkit: min disparity = farther


def test_d1_counts_per_image_and_pooled():
    gt = torch.tensor([[[10.0, 100.0, 100.0, 10.0, 0.0]]])
    disp = torch.tensor([[[12.9, 104.0, 106.0, 0.0, 50.0]]])
    # 2.9 px: fine; 4 px but 4 % of 100: fine; 6 px and 6 %: bad; missing: bad; no gt: ignored
    bad, n = d1_counts(disp, gt)
    assert bad.tolist() == [2] and n.tolist() == [4]
    # two images of 4 and 1 gt pixels: per-image mean (0.5 + 1) / 2 differs from the pooled 3 / 5
    bad, n = d1_counts(torch.cat([disp, torch.tensor([[[0.0, 0, 0, 0, 0]]])]),
                       torch.cat([gt, torch.tensor([[[0.0, 0, 0, 0, 9.0]]])]))
    assert (bad / n).tolist() == [0.5, 1.0] and bad.sum() / n.sum() == pytest.approx(3 / 5)
    assert d1_all(np.zeros((1, 3)), np.array([[2.5, 3.0, 10.0]])) == 1.0  # missing: -1 px, bad for gt > 2 px
    assert np.isnan(d1_all(disp.numpy(), np.zeros((1, 1, 5))))
    assert d1_all(disp.numpy(), gt.numpy(), (disp > 0).numpy()) == pytest.approx(1 / 3)  # estimated pixels only


def test_d1_scores_a_pixel_the_fill_leaves_empty_as_an_estimate_of_minus_one_px():
    # the stereo devkit interpolates the background, then scores a pixel still empty as the estimate -1 px: an
    # outlier only where |d_gt + 1| > 3 px (and 5 %), i.e. where the true disparity is above 2 px
    gt = torch.tensor([[8.0, 8.0, 8.0, 8.0],
                       [1.5, 2.0, 2.5, 40.0],  # gt of the row that stays empty: far (< 2 px, = 2 px) and near
                       [8.0, 8.0, 8.0, 8.0]], dtype=torch.float64)
    disp = torch.tensor([[8.0, 8.0, 8.0, 8.0],
                         [0.0, 0.0, 0.0, 0.0],  # an empty row between two rows with estimates
                         [8.0, 8.0, 8.0, 8.0]], dtype=torch.float64)
    filled = fill_disparity(disp)
    assert (filled[1] == 0).all()  # the devkit's fill leaves it empty
    bad, n = d1_counts(filled, gt)
    assert n.item() == 12 and bad.item() == 2  # 2.5 px (3.5 px off) and 40 px; 1.5 and 2 px are within 3 px of -1
    assert d1_all(filled, gt) == pytest.approx(2 / 12)
    unfilled = torch.tensor([[0.0, 0.0], [5.0, 0.0]], dtype=torch.float64)  # unfilled holes are scored alike
    assert d1_counts(unfilled, torch.tensor([[1.0, 30.0], [5.0, 2.1]], dtype=torch.float64))[0].item() == 2


def test_kitti_crop_is_bottom_centre_1216x352():
    assert kitti_crop_box(375, 1242) == (23, 13)  # the official intrinsics' shift for 1242x375
    assert kitti_crop_box(370, 1224) == (18, 4)
    x = np.arange(375 * 1242).reshape(375, 1242)
    c = kitti_crop(x)
    assert c.shape == (352, 1216) and c[0, 0] == x[23, 13] and c[-1, -1] == x[-1, 13 + 1215]
    assert kitti_crop(torch.zeros(2, 1, 376, 1241)).shape == (2, 1, 352, 1216)
    with pytest.raises(DepthsegError, match="at least 1216x352, got 1215x400"):
        kitti_crop_box(400, 1215)


def test_the_evaluator_does_not_import_the_stereo_matcher():
    code = ("import sys, depthseg.depth.evaluate; "
            "assert 'depthseg.depth.stereo' not in sys.modules, 'stereo imported'")
    subprocess.run([sys.executable, "-c", code], check=True)
