"""Multi-scale + flip inference (depthseg.segmentation.multiscale) through evaluate-seg and predict on real
train-seg checkpoints: one scale is the single-scale path bit for bit, a symmetric scene's flipped prediction is
mirror-symmetric, HHA is recomputed at every scale, the views' softmax is averaged at the label's size."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from torch.nn import functional as nnf

from depthseg.cli import main
from depthseg.engine.config import TrainConfig, config_to_yaml
from depthseg.io.images import read_png_unchanged
from depthseg.segmentation.config import DataConfig, ModelConfig, SegConfig
from depthseg.segmentation.inference import FramePredictor
from depthseg.segmentation.multiscale import Frame, Views, segment
from depthseg.segmentation.transforms import AugmentConfig
from tests.seg_fixtures import TINY_H, TINY_K, TINY_W, make_tiny_layout

_RUNS: dict[str, Path] = {}


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """A tiny dataset and two one-step train-seg checkpoints of SSMA: ``hha`` (HHA, trained at resize 0.5) and
    ``depth`` (one-channel depth, no hole filling, resize 1)."""
    if not _RUNS:
        tmp = tmp_path_factory.mktemp("multiscale")
        data = make_tiny_layout(tmp / "data", n_train=2, n_val=3)
        for name, encoding, fill, resize in (("hha", "hha", "ipbasic", 0.5), ("depth", "depth", "none", 1.0)):
            torch.manual_seed(0)
            cfg = SegConfig(
                train=dataclasses.replace(TrainConfig(), steps=1, batch_size=2, lr=1e-3, optimizer="adam",
                                          device="cpu", output_dir=str(tmp / "runs" / name), progress=False,
                                          workers=0, tensorboard=False),
                model=ModelConfig(arch="ssma", backbone="resnet18", width=0.125, weights_backbone="none"),
                data=DataConfig(root=str(data), depth_source="sgbm"),
                depth=dataclasses.replace(SegConfig().depth, name=encoding, fill=fill),
                augment=AugmentConfig(crop=(32, 64), val_size=(0, 0), photometric=False, resize=resize))
            (tmp / f"{name}.yaml").write_text(config_to_yaml(cfg))
            assert main(["train-seg", "--config", str(tmp / f"{name}.yaml")]) == 0
            _RUNS[name] = tmp / "runs" / name / "checkpoints" / "last.pt"
        _RUNS["data"], _RUNS["tmp"] = data, tmp
    return _RUNS


def _evaluate(runs, name: str, out: str, *extra: str, data: Path | None = None) -> tuple[dict, dict]:
    folder = runs["tmp"] / out
    assert main(["evaluate-seg", "--checkpoint", str(runs[name]), "--data", str(data or runs["data"]), "--out",
                 str(folder), "--save-predictions", *extra]) == 0
    metrics = json.loads((folder / "metrics.json").read_text())
    return metrics, {p.stem: read_png_unchanged(p) for p in sorted((folder / "pred").glob("*.png"))}


def _reference(ckpt: Path, data: Path, fid: str, shape: tuple[int, int]) -> np.ndarray:
    """The single-scale prediction written out step by step: depth_input warped to the training scale, the image
    resized, both padded to 32, the model, the crop, the logits resized to the label, the argmax."""
    from depthseg.encodings import depth_input, normalise_rgb
    from depthseg.io.images import read_rgb
    from depthseg.segmentation.checkpoint import load_segmenter
    from depthseg.segmentation.inference import _resize_depth

    built = load_segmenter(ckpt)
    s = built.config.augment.resize
    rgb = read_rgb(data / "image_2" / f"{fid}.png")
    H, W = rgb.shape[:2]
    h, w = max(1, round(H * s)), max(1, round(W * s))
    depth = depth_input(data, fid, "sgbm", built.encoding,
                        warp=None if (h, w) == (H, W) else lambda d, K: _resize_depth(d, K, (h, w)))
    x = torch.from_numpy(normalise_rgb(rgb))[None]
    if (h, w) != (H, W):
        x = nnf.interpolate(x, size=(h, w), mode="bilinear", align_corners=False)
    d = torch.from_numpy(depth)[None]
    pad = (0, -w % 32, 0, -h % 32)
    with torch.no_grad():
        logits = built.model(nnf.pad(x, pad, mode="replicate"), nnf.pad(d, pad, mode="replicate"))["out"]
    logits = nnf.interpolate(logits[:, :, :h, :w], size=shape, mode="bilinear", align_corners=False)
    return logits[0].argmax(0).to(torch.uint8).numpy()


def test_one_scale_without_flip_is_the_single_scale_prediction(runs):
    base, preds = _evaluate(runs, "hha", "eval_default")
    assert (base["scales"], base["flip"]) == ([1.0], False)
    for fid, pred in preds.items():
        assert np.array_equal(pred, _reference(runs["hha"], runs["data"], fid, pred.shape)), fid
    one, one_preds = _evaluate(runs, "hha", "eval_scale1", "--scales", "1")
    batched, batched_preds = _evaluate(runs, "hha", "eval_batch2", "--batch", "2")
    for other, other_preds in ((one, one_preds), (batched, batched_preds)):
        assert other["confusion"] == base["confusion"] and other["miou"] == base["miou"]
        assert all(np.array_equal(other_preds[k], preds[k]) for k in preds)
    ms, ms_preds = _evaluate(runs, "hha", "eval_ms", "--scales", "0.5,1,1.5", "--flip", "--batch", "2")
    assert (ms["scales"], ms["flip"]) == ([0.5, 1.0, 1.5], True)
    assert any(not np.array_equal(ms_preds[k], preds[k]) for k in preds)  # the views changed something


def _symmetric_layout(root: Path) -> Path:
    """The tiny layout made left-right symmetric: mirrored images, labels, depth (with holes) and lidar, and a
    principal point at the image's centre."""
    make_tiny_layout(root, n_train=1, n_val=2)
    half = TINY_W // 2
    for fid in (p.stem for p in (root / "image_2").glob("*.png")):
        for sub, flags in (("image_2", cv2.IMREAD_COLOR), ("semantic", cv2.IMREAD_UNCHANGED),
                           ("depth/sgbm", cv2.IMREAD_UNCHANGED), ("velodyne_raw", cv2.IMREAD_UNCHANGED)):
            a = cv2.imread(str(root / sub / f"{fid}.png"), flags)
            a[:, half:] = a[:, :half][:, ::-1]
            cv2.imwrite(str(root / sub / f"{fid}.png"), a)
        K = TINY_K.copy()
        K[0, 2] = (TINY_W - 1) / 2
        (root / "calib" / f"{fid}.json").write_text(json.dumps(
            {"K": K.tolist(), "baseline": 0.54, "image_size": [TINY_W, TINY_H]}))
    return root


def test_flip_of_a_symmetric_scene_is_mirror_symmetric(runs):
    data = _symmetric_layout(runs["tmp"] / "symmetric")
    _, plain = _evaluate(runs, "depth", "sym_plain", data=data)
    _, flipped = _evaluate(runs, "depth", "sym_flip", "--flip", data=data)
    # the network alone is not mirror-equivariant (else the test below could not fail)
    assert sum(int((p != p[:, ::-1]).sum()) for p in plain.values()) > 0
    for fid, pred in flipped.items():
        assert np.array_equal(pred, pred[:, ::-1]), fid


def test_hha_is_recomputed_at_every_scale(runs):
    """The depth input the network sees at each scale is HHA of the filled map resized (nearest) with K scaled."""
    from depthseg.data.layout import DatasetLayout
    from depthseg.encodings import DepthEncoding, encode, prepare
    from depthseg.encodings.network_input import read_source_depth

    seen: list[tuple[int, ...]] = []
    depths: dict[tuple[int, int], torch.Tensor] = {}

    class Spy(torch.nn.Module):
        def forward(self, rgb, depth):
            seen.append(tuple(rgb.shape))
            return torch.zeros(rgb.shape[0], 19, *rgb.shape[-2:])

    enc = DepthEncoding(name="hha")
    seg = FramePredictor(Spy(), inputs=("rgb", "depth"), encoding=enc)
    layout, fid = DatasetLayout(runs["data"]), "000003_10"
    frame = seg.dataset_frame(layout, fid, (TINY_H, TINY_W), depth_source="sgbm")
    for size in ((24, 48), (72, 144)):
        depths[size] = frame.inputs_at(size)["depth"]
    seg.segment([frame], Views((0.5, 1.5), flip=True))
    assert seen == [(2, 3, 32, 64), (2, 3, 96, 160)]  # each scale's view and its mirror, padded to 32
    filled = prepare(read_source_depth(layout, "sgbm", fid), enc)
    for (h, w), got in depths.items():
        K = TINY_K.copy()
        K[0] *= w / TINY_W
        K[1] *= h / TINY_H
        expected = encode(cv2.resize(filled, (w, h), interpolation=cv2.INTER_NEAREST), K, enc)
        assert torch.equal(got, torch.from_numpy(expected)), (h, w)
    assert not torch.equal(nnf.interpolate(depths[(72, 144)][None], size=(24, 48), mode="nearest")[0],
                           depths[(24, 48)])  # not one map resized: HHA of each size


def test_views_average_the_softmax_at_the_labels_size():
    """A stub whose logits are known: class 1 scores 5 on the left half of what the network sees, class 2 scores 6
    at the half-size view only. At a left-half pixel the four views give softmax (0,5,6), its mirror (0,0,6),
    (0,5,0) and (0,0,0); their mean is the probability."""

    def logits_of(inputs):
        x = inputs["rgb"]
        out = torch.zeros(x.shape[0], 3, *x.shape[-2:])
        out[:, 1, :, : x.shape[-1] // 2] = 5.0
        if x.shape[-2] == 24:
            out[:, 2] = 6.0
        return out

    frame = Frame(lambda size: {"rgb": torch.zeros(1, *size)}, (48, 96), (48, 96))
    preds, probs = segment([frame], logits_of, Views((0.5, 1.0), flip=True), probabilities=True)
    e5, e6 = math.exp(5.0), math.exp(6.0)
    views = [np.array(v) / sum(v) for v in ((1, e5, e6), (1, 1, e6), (1, e5, 1), (1, 1, 1))]
    expected = np.mean(views, axis=0)
    np.testing.assert_allclose(probs[0][:, :, :40].numpy(), expected[:, None, None] * np.ones((3, 48, 40)), rtol=1e-5)
    np.testing.assert_allclose(probs[0].numpy()[:, :, ::-1], probs[0].numpy(), atol=1e-6)  # flip: symmetric
    assert (preds[0] == 2).all()  # class 2 leads everywhere: 0.52 against class 1's 0.40 (left half)
    one = segment([frame], logits_of, Views((1.0,)))[0]
    assert (one[:, :48] == 1).all() and (one[:, 48:] == 0).all()  # one view: the argmax of its logits


def test_predict_matches_evaluate_and_records_the_views(runs, tmp_path):
    """predict on the dataset's own images, depth and calibration gives evaluate-seg's predictions (HHA at the
    training scale 0.5: the depth is resized before it is encoded, as in training), with and without views."""
    data = runs["data"]
    for extra, evaluation in (((), "eval_default"), (("--scales", "0.5,1,1.5", "--flip", "--batch", "2"),
                                                     "eval_ms")):
        if not (runs["tmp"] / evaluation).is_dir():
            _evaluate(runs, "hha", evaluation, *extra)
        out = tmp_path / f"pred_{evaluation}"
        assert main(["predict", "--checkpoint", str(runs["hha"]), "--images", str(data / "image_2"), "--depth",
                     str(data / "depth" / "sgbm"), "--calib", str(data / "calib"), "--out", str(out), *extra]) == 0
        record = json.loads((out / "predict.json").read_text())
        assert record["flip"] == ("--flip" in extra) and record["scales"] == ([0.5, 1.0, 1.5] if extra else [1.0])
        for p in sorted((runs["tmp"] / evaluation / "pred").glob("*.png")):
            assert np.array_equal(read_png_unchanged(out / "pred" / p.name), read_png_unchanged(p)), (evaluation, p)


def test_bad_view_options_are_one_line_errors(runs, capsys):
    data, out = runs["data"], runs["tmp"] / "bad"
    for argv, message in ((["--checkpoint", str(runs["hha"]), "--scales", "0,1"], "--scales 0,1: expected"),
                          (["--checkpoint", str(runs["hha"]), "--scales", "1,a"], "--scales 1,a: expected"),
                          (["--checkpoint", str(runs["hha"]), "--batch", "0"], "--batch 0: must be at least 1"),
                          (["--predictions", str(out), "--flip"], "--scales, --flip and --batch apply to")):
        assert main(["evaluate-seg", *argv, "--data", str(data), "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
    assert not out.exists()
