"""The torchmetrics wrapper of the depth metrics, as the engine's validation loop uses it."""

import math

import pytest
import torch

from depthseg.depth.metrics import depth_errors
from depthseg.depth.val_metric import DepthErrorMetric


def _batch(seed, B=2, H=12, W=10):
    g = torch.Generator().manual_seed(seed)
    gt = torch.rand(B, 1, H, W, generator=g) * 40 + 5
    gt[:, :, : H // 3] = 0  # no ground truth at the top
    lidar = torch.zeros_like(gt)
    lidar[:, :, H // 2::2, ::2] = gt[:, :, H // 2::2, ::2]  # rows above H/2 are the upper scene
    pred = gt + torch.randn(B, 1, H, W, generator=g)
    pred[:, :, : H // 3] = 30.0
    return pred, gt, lidar


def test_per_image_means_by_region_match_the_functional_metrics():
    pred, gt, lidar = _batch(0)
    gt[1, :, 6:11] = 0  # image 1 has far fewer lower-scene pixels: a pooled RMSE would weigh it less
    gt[0, :, :6] = 0  # image 0 has no upper-scene ground truth: left out of the upper means
    m = DepthErrorMetric(regions=("all", "lower", "upper"))
    m.update(pred, gt, sparse_lidar=lidar)
    out = m.compute()
    lower = torch.zeros(2, 12, 10, dtype=torch.bool)
    lower[:, 6:] = True
    per = depth_errors(pred[:, 0], gt[:, 0], lower)["rmse_mm"]
    assert out["lower/rmse_mm"].item() == pytest.approx(per.mean().item())
    pooled = ((pred - gt)[(gt > 0) & lower[:, None]] ** 2).mean().sqrt().item() * 1000
    assert abs(per.mean().item() - pooled) > 1.0
    assert out["lower/n_frames"].item() == 2 and out["upper/n_frames"].item() == 1
    upper1 = depth_errors(pred[1, 0], gt[1, 0], ~lower[1])["rmse_mm"]
    assert out["upper/rmse_mm"].item() == pytest.approx(upper1.item())
    assert out["upper/n_valid_px"].item() == int(((gt > 0) & ~lower[:, None]).sum())
    assert set(out) >= {"all/rmse_mm", "upper/rmse_mm", "lower/silog", "upper/completeness"}


def test_batches_and_processes_add_up_to_one_pass():
    """Sum states: two ranks each seeing part of the (unpadded) set give the single-process result."""
    batches = [_batch(s) for s in range(3)]
    one = DepthErrorMetric(metrics=("rmse_mm", "delta1"))
    for b in batches:
        one.update(b[0], b[1], sparse_lidar=b[2])
    rank0, rank1 = DepthErrorMetric(metrics=("rmse_mm", "delta1")), DepthErrorMetric(metrics=("rmse_mm", "delta1"))
    rank0.update(*batches[0][:2], sparse_lidar=batches[0][2])
    for b in batches[1:]:
        rank1.update(b[0], b[1], sparse_lidar=b[2])
    rank0.merge_state(rank1)  # what the DDP "sum" reduction does
    a, b = one.compute(), rank0.compute()
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].item() == pytest.approx(b[k].item())
    one.reset()
    with pytest.warns(UserWarning, match="before the ``update``"):
        assert math.isnan(one.compute()["all/rmse_mm"].item())


def test_options_and_input_checks():
    pred, gt, lidar = _batch(1)
    m = DepthErrorMetric(convention="scadc", holes="estimated", regions=("all",))
    m.update(pred[:, 0], gt[:, 0])  # [B, H, W] works too, and "all" needs no lidar
    assert "all/rmse_m" in m.compute()
    with pytest.raises(ValueError, match="need sparse_lidar"):
        DepthErrorMetric().update(pred, gt)
    with pytest.raises(ValueError, match="unknown metric"):
        DepthErrorMetric(metrics=("rmse_m",))  # KITTI gives rmse_mm
    with pytest.raises(ValueError, match="regions must be"):
        DepthErrorMetric(regions=("sky",))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_the_same_numbers_on_the_gpu():
    pred, gt, lidar = _batch(2)
    pred[0, :, 5:7] = 0  # holes for the devkit fill
    cpu, gpu = DepthErrorMetric(), DepthErrorMetric().cuda()
    cpu.update(pred, gt, sparse_lidar=lidar)
    gpu.update(pred.cuda(), gt.cuda(), sparse_lidar=lidar.cuda())
    a, b = cpu.compute(), gpu.compute()
    for k in a:
        assert b[k].device.type == "cuda"
        assert a[k].item() == pytest.approx(b[k].item(), rel=1e-9, nan_ok=True)
