"""The checkpoint-side glue with a stub model: padding to the stride, predictions, a KITTI submission."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_png
from depthseg.io.images import read_png_unchanged
from depthseg.segmentation.inference import FramePredictor
from depthseg.segmentation.predict import find_images, predict_images


class RedIsCar(torch.nn.Module):
    """Car (train id 13) where the red channel is above 0.5, road (0) elsewhere; checks the padded size."""

    def forward(self, x):
        assert x.shape[-2] % 32 == 0 and x.shape[-1] % 32 == 0
        logits = torch.zeros(x.shape[0], 19, *x.shape[-2:])
        logits[:, 0] = 0.5
        logits[:, 13] = x[:, 0]
        return {"out": logits}


def _to01(rgb):
    return rgb.astype(np.float32).transpose(2, 0, 1) / 255


def test_segmenter_pads_and_crops_back():
    rgb = np.zeros((21, 45, 3), np.uint8)
    rgb[:, :10, 0] = 255
    seg = FramePredictor(RedIsCar(), normalize_rgb=_to01)
    pred = seg.predict(rgb)
    assert pred.shape == (21, 45) and pred.dtype == np.uint8
    assert (pred[:, :10] == 13).all() and (pred[:, 10:] == 0).all()
    assert seg.predict(rgb, shape=(42, 90))[:, :20].min() == 13   # logits resized to a label's size
    half = FramePredictor(RedIsCar(), normalize_rgb=_to01, scale=0.5)  # a model trained on half-size frames
    assert half.input_size((21, 45)) == (10, 22)
    assert (half.predict(rgb)[:, :8] == 13).all() and (half.predict(rgb)[:, 12:] == 0).all()
    with pytest.raises(ValueError, match="encoding"):
        FramePredictor(RedIsCar(), inputs=("rgb", "depth"))


def test_kitti_submission_writes_label_ids(tmp_path):
    images = tmp_path / "image_2"
    for i in range(2):
        rgb = np.zeros((20, 40, 3), np.uint8)
        rgb[:, :8, 2] = 255  # red (files are BGR)
        atomic_write_png(images / f"{i:06d}_10.png", rgb)
    out = tmp_path / "submission"
    seg = FramePredictor(RedIsCar(), normalize_rgb=_to01)
    assert predict_images(seg, find_images(images, kitti_names=True), out, kitti_submission=True) == 2
    ids = read_png_unchanged(out / "000001_10.png")
    assert ids.dtype == np.uint8 and set(np.unique(ids[:, :8])) == {26} and set(np.unique(ids[:, 8:])) == {7}
    assert json.loads((out / "predict.json").read_text())["frames"] == ["000000_10", "000001_10"]
    with pytest.raises(DepthsegError, match="--overwrite"):
        predict_images(seg, find_images(images), out)
    predict_images(seg, find_images(images), out, overwrite=True)
    assert read_png_unchanged(out / "pred" / "000000_10.png")[0, 0] == 13
    atomic_write_png(images / "frame.png", np.zeros((20, 40, 3), np.uint8))
    with pytest.raises(DepthsegError, match="%06d_10"):
        find_images(images, kitti_names=True)


def test_real_ssma_through_depth_input_and_evaluation(tmp_path):
    """A tiny untrained SSMA on RGB + one-channel depth read through depth_input: the glue runs end to end."""
    import ssma
    from depthseg.data.layout import DatasetLayout
    from depthseg.encodings import DepthEncoding
    from depthseg.io.depth_png import write_depth_png
    from depthseg.segmentation.evaluate import dataset_frames_for, evaluate_predictions

    torch.manual_seed(0)
    H, W = 30, 50   # not multiples of 32
    rng = np.random.default_rng(0)
    data = tmp_path / "data"
    for fid in ("a", "b"):
        atomic_write_png(data / "image_2" / f"{fid}.png", rng.integers(0, 255, (H, W, 3), dtype=np.uint8))
        atomic_write_png(data / "semantic" / f"{fid}.png", rng.integers(0, 19, (H, W)).astype(np.uint8))
        write_depth_png(data / "depth" / "sgbm" / f"{fid}.png", rng.uniform(3, 60, (H, W)).astype(np.float32))
        (data / "calib").mkdir(exist_ok=True)
        (data / "calib" / f"{fid}.json").write_text(json.dumps(
            {"K": [[40.0, 0, W / 2], [0, 40.0, H / 2], [0, 0, 1]], "baseline": 0.54, "image_size": [W, H]}))
    model = ssma.ssma(backbone="resnet18", width=0.125, depth_channels=1)
    seg = FramePredictor(model, inputs=("rgb", "depth"), encoding=DepthEncoding(name="depth", fill="none"))
    layout = DatasetLayout(data)
    predictor = lambda layout, fid, shape: seg(layout, fid, shape, depth_source="sgbm")  # noqa: E731
    r = evaluate_predictions(dataset_frames_for(layout, ["a", "b"], predictor))
    assert r["frames"] == ["a", "b"] and r["pixels"] == 2 * H * W and 0 <= r["miou"] <= 1
    with pytest.raises(DepthsegError, match="--depth"):
        seg(layout, "a", (H, W))
