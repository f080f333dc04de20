import math

import numpy as np
import pytest
import torch

from depthseg.depth.metrics import KITTI, SCADC, SSDC, depth_errors
from depthseg.geometry.regions import region_masks, stacked_region_masks, top_lidar_row, upper_scene_mask


def _scalars(d):
    return {k: v.item() for k, v in d.items()}


def test_kitti_convention_known_answers():
    gt = np.array([[10.0, 20.0, 0.05, 0.0]])  # 0 is not ground truth; 0.05 m is (the devkit scores every gt > 0)
    pred = np.array([[11.0, 20.0, 0.05, 7.0]])
    m = _scalars(depth_errors(pred, gt, convention=KITTI))
    assert m["n_valid_px"] == 3 and m["n_scored_px"] == 3 and m["n_unfilled_px"] == 0
    assert m["rmse_mm"] == pytest.approx(math.sqrt(1 / 3) * 1000)
    assert m["mae_mm"] == pytest.approx(1000 / 3)
    inv = 1 / 11 - 1 / 10  # 1/m
    assert m["irmse_per_km"] == pytest.approx(math.sqrt(inv**2 / 3) * 1000)
    assert m["imae_per_km"] == pytest.approx(abs(inv) / 3 * 1000)
    assert m["abs_rel"] == pytest.approx(0.1 / 3)
    assert m["sq_rel_devkit"] == pytest.approx(0.01 / 3)  # mean (e/g)^2: the depth devkit's
    assert m["sq_rel_eigen_m"] == pytest.approx(0.1 / 3)  # mean e^2/g in metres: Eigen's
    d = np.log([10, 20, 0.05]) - np.log([11, 20, 0.05])
    assert m["silog"] == pytest.approx(100 * math.sqrt(np.mean(d**2) - np.mean(d) ** 2))
    assert m["delta1"] == 1.0 and m["completeness"] == 1.0
    ssdc = _scalars(depth_errors(pred, gt, convention=SSDC))  # SSDC's 0.1 m threshold drops the 0.05 m pixel
    assert ssdc["n_valid_px"] == 2 and ssdc["rmse_mm"] == pytest.approx(math.sqrt(0.5) * 1000)


def test_silog_is_scale_invariant():
    rng = np.random.default_rng(0)
    gt = rng.uniform(2, 80, (6, 7))
    pred = gt * np.exp(rng.normal(0, 0.1, gt.shape))
    a = depth_errors(pred, gt)["silog"].item()
    assert depth_errors(3.0 * pred, gt)["silog"].item() == pytest.approx(a)
    assert depth_errors(gt * 2.0, gt)["silog"].item() == pytest.approx(0.0, abs=1e-6)


def test_scadc_convention_caps_at_50m_and_uses_metres():
    gt = np.array([[10.0, 50.0, 60.0, 0.05]])
    pred = np.array([[12.0, 25.0, 1.0, 0.05]])
    m = _scalars(depth_errors(pred, gt, convention="scadc"))
    assert m["n_valid_px"] == 3  # 60 m is out; 0.05 m is in (0 < gt)
    err = np.array([2.0, -25.0, 0.0])
    assert m["rmse_m"] == pytest.approx(np.sqrt(np.mean(err**2)))
    assert m["mae_m"] == pytest.approx(np.mean(np.abs(err)))
    inv = 1 / np.array([12, 25, 0.05]) - 1 / np.array([10, 50, 0.05])
    assert m["irmse_per_m"] == pytest.approx(np.sqrt(np.mean(inv**2)))
    assert m["delta1"] == pytest.approx(2 / 3)  # 12/10 ok, 50/25 = 2 bad, exact ok
    assert m["delta2"] == pytest.approx(2 / 3) and m["delta3"] == pytest.approx(2 / 3)  # 2 > 1.25^3 = 1.95
    k = _scalars(depth_errors(pred, gt, convention=KITTI))
    assert k["n_valid_px"] == 4 and k["rmse_mm"] > 1000 * m["rmse_m"]  # includes the 60 m pixel
    assert SCADC.metric_names()[0] == "rmse_m"


def test_devkit_holes_fill_with_the_nearer_neighbour_then_score_every_pixel():
    gt = np.full((2, 4), 10.0)
    pred = np.array([[10.0, 0.0, 0.0, 20.0], [0.0, 0.0, 12.0, 0.0]])
    m = _scalars(depth_errors(pred, gt))  # KITTI, holes="devkit" are the defaults
    # row 0 -> 10 10 10 20 (the nearer of 10 and 20); row 1 -> 12 12 12 12 (row ends extended)
    err = np.array([0, 0, 0, 10, 2, 2, 2, 2.0])
    assert m["n_scored_px"] == 8 and m["rmse_mm"] == pytest.approx(1000 * np.sqrt(np.mean(err**2)))
    assert m["completeness"] == pytest.approx(3 / 8)  # of the map itself, before the fill
    est = _scalars(depth_errors(pred, gt, holes="estimated"))
    assert est["n_scored_px"] == 3 and est["rmse_mm"] == pytest.approx(1000 * np.sqrt((100 + 4) / 3))


def test_pixels_the_devkit_leaves_empty_score_as_its_invalid_marker():
    gt = np.full((3, 2), 4.0)
    pred = np.array([[4.0, 4.0], [0.0, 0.0], [4.0, 4.0]])  # an empty row between rows with estimates
    m = _scalars(depth_errors(pred, gt))
    assert m["n_unfilled_px"] == 2 and m["n_scored_px"] == 6
    assert m["mae_mm"] == pytest.approx(1000 * 2 * 5.0 / 6)  # |-1 - 4| = 5 m on two pixels
    assert m["imae_per_km"] == pytest.approx(1000 * 2 * (1 + 1 / 4) / 6)
    assert m["delta1"] == pytest.approx(4 / 6) and m["silog"] == pytest.approx(0.0)  # SILog leaves them out
    none = _scalars(depth_errors(np.zeros((3, 2)), gt))
    assert none["completeness"] == 0.0 and none["mae_mm"] == pytest.approx(5000.0)
    empty = _scalars(depth_errors(pred, np.zeros((3, 2))))
    assert empty["n_valid_px"] == 0 and math.isnan(empty["completeness"]) and math.isnan(empty["rmse_mm"])


def test_abstaining_no_longer_pays_in_the_kitti_way():
    """A map that keeps only its best 1 % of pixels beat the dense map under the old default (errors over
    estimated pixels); the KITTI way (devkit fill, every pixel) ranks it below."""
    rng = np.random.default_rng(1)
    H, W = 40, 100
    gt = np.broadcast_to(np.linspace(5, 60, H)[:, None], (H, W)).copy() + rng.uniform(0, 20, (H, W))
    dense = gt + rng.normal(0, 1.0, gt.shape)
    err = np.abs(dense - gt)
    best = dense * (err <= np.quantile(err, 0.01))
    kitti = {n: depth_errors(p, gt)["rmse_mm"].item() for n, p in (("dense", dense), ("best", best))}
    est = {n: depth_errors(p, gt, holes="estimated")["rmse_mm"].item() for n, p in (("dense", dense), ("best", best))}
    assert est["best"] < 0.1 * est["dense"]  # the over-estimated-pixels view rewards abstaining
    assert kitti["best"] > 3 * kitti["dense"]  # the KITTI way does not


def test_batched_broadcast_over_regions_equals_one_image_at_a_time():
    rng = np.random.default_rng(2)
    B, H, W = 3, 12, 16
    gt = rng.uniform(1, 50, (B, 1, H, W)) * (rng.random((B, 1, H, W)) > 0.3)
    pred = (gt + rng.normal(0, 1, gt.shape)) * (rng.random((B, 1, H, W)) > 0.2)
    lidar = gt[:, 0] * (rng.random((B, H, W)) > 0.8)
    lidar[:, : H // 3] = 0
    masks = stacked_region_masks(torch.from_numpy(lidar))  # [B, 3, H, W]
    for holes in ("devkit", "estimated"):
        batch = depth_errors(torch.from_numpy(pred).float(), torch.from_numpy(gt).float(), masks, holes=holes)
        assert batch["rmse_mm"].shape == (B, 3) and batch["n_valid_px"].dtype == torch.int64
        for b in range(B):
            for r in range(3):
                one = depth_errors(pred[b, 0], gt[b, 0], masks[b, r].numpy(), holes=holes)
                for k, v in one.items():
                    np.testing.assert_allclose(batch[k][b, r].item(), v.item(), rtol=1e-5, equal_nan=True)


def test_upper_scene_above_each_columns_top_return():
    lidar = np.zeros((6, 5))
    lidar[3, 0] = 5.0
    lidar[[2, 4], 1] = 5.0
    lidar[5, 4] = 5.0  # columns 2, 3 have none: interpolated between 2 (col 1) and 5 (col 4)
    assert top_lidar_row(lidar).tolist() == [3, 2, 3, 4, 5]
    upper = upper_scene_mask(lidar)
    assert isinstance(upper, np.ndarray)
    assert upper[:, 0].tolist() == [True, True, True, False, False, False]
    assert upper.sum() == 3 + 2 + 3 + 4 + 5
    masks = region_masks(lidar)
    assert (masks["lower"] == ~upper).all() and masks["all"].all()
    assert upper_scene_mask(np.zeros((3, 2))).all()
    batch = torch.from_numpy(np.stack([lidar, np.zeros_like(lidar)]))  # a batch, on tensors
    assert top_lidar_row(batch).tolist() == [[3, 2, 3, 4, 5], [6] * 5]
    assert torch.equal(upper_scene_mask(batch)[0], torch.from_numpy(upper))


def test_region_metrics_and_upper_completeness():
    H, W = 4, 3
    lidar = np.zeros((H, W))
    lidar[2, :] = 8.0  # rows 0, 1 are upper
    gt = np.full((H, W), 8.0)
    gt[0, :] = 0.0  # sky: no ground truth
    pred = np.full((H, W), 8.0)
    pred[1, 0] = 0.0  # one upper pixel without estimate
    pred[1, 1] = 16.0  # one upper pixel off by 2x
    masks = region_masks(lidar)
    up = _scalars(depth_errors(pred, gt, masks["upper"], SCADC, "estimated"))
    assert up["n_valid_px"] == 3 and up["completeness"] == pytest.approx(2 / 3)
    assert up["completeness_delta1"] == pytest.approx(1 / 3)
    assert up["rmse_m"] == pytest.approx(math.sqrt(64 / 2))
    low = _scalars(depth_errors(pred, gt, masks["lower"], SCADC, "estimated"))
    assert low["rmse_m"] == 0.0 and low["completeness"] == 1.0
