"""Segmentation samples, the joint augmentation and import-cityscapes."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch

from depthseg import cli
from depthseg.data.layout import DatasetLayout
from depthseg.encodings import DepthEncoding
from depthseg.engine.seeding import SeededSamples
from depthseg.errors import DepthsegError
from depthseg.io.depth_png import read_depth_png
from depthseg.segmentation.dataset import SegmentationDataset, read_train_ids
from depthseg.segmentation.transforms import AugmentConfig, JointTransform
from tests.seg_fixtures import TINY_H, TINY_K, TINY_W, make_tiny_layout

AUG = AugmentConfig(resize=1.0, scale=(0.7, 1.4), crop=(32, 64), flip=True, photometric=True, val_size=(48, 96))


def test_samples_of_each_modality(tmp_path):
    root = make_tiny_layout(tmp_path / "d")
    for modality, keys in (("rgb", {"rgb"}), ("depth", {"depth"}), ("rgbd", {"rgb", "depth"})):
        ds = SegmentationDataset(root, "train", modality, "sgbm", DepthEncoding(name="hha"), AUG, train=True)
        s = ds[0]
        assert set(s) == keys | {"label", "index"}
        assert s["label"].shape == (32, 64) and s["label"].dtype == torch.int64
        for k in keys:
            assert s[k].shape == (3, 32, 64) and s[k].dtype == torch.float32
        assert set(s["label"].unique().tolist()) <= {0, 2, 10, 255}
    val = SegmentationDataset(root, "val", "rgbd", "sgbm", DepthEncoding(name="depth"), AUG, train=False)
    s = val[0]
    assert s["depth"].shape == (1, TINY_H, TINY_W) and (s["depth"] > 0).all()  # holes filled


def test_augmentation_is_deterministic_per_sample_seed(tmp_path):
    root = make_tiny_layout(tmp_path / "d")
    ds = SeededSamples(SegmentationDataset(root, "train", "rgbd", "sgbm", DepthEncoding(name="jet"), AUG, train=True))
    a, b, c = ds[(1, 123)], ds[(1, 123)], ds[(1, 124)]
    for k in ("rgb", "depth", "label"):
        assert torch.equal(a[k], b[k])
    assert not all(torch.equal(a[k], c[k]) for k in ("rgb", "depth", "label"))


def test_joint_geometry_moves_label_depth_and_k_together():
    t = JointTransform(AugmentConfig(resize=0.8, scale=(0.6, 1.6), crop=(40, 80), photometric=True), train=True)
    h, w = 60, 120
    K = np.array([[100.0, 0.0, 57.0], [0.0, 100.0, 25.0], [0.0, 0.0, 1.0]])
    point = np.array([0.6, 0.3, 3.0])  # a 3-D point and the pixel it projects to
    u, v = (K[:2, :2] @ (point[:2] / point[2]) + K[:2, 2]).round().astype(int)
    label = np.full((h, w), 5, np.uint8)
    label[v - 1:v + 2, u - 1:u + 2] = 7  # the marker
    depth = np.full((h, w), 10.0, np.float32)
    depth[v - 1:v + 2, u - 1:u + 2] = 3.0
    image = np.full((h, w, 3), 100, np.uint8)
    image[label == 7] = (200, 50, 50)
    seen = 0
    for seed in range(40):
        np.random.seed(seed)
        out = t(image, label, depth, K)
        assert out["image"].shape == (40, 80, 3) and out["label"].shape == out["depth"].shape == (40, 80)
        assert set(np.unique(out["label"])) <= {5, 7, 255}  # nearest: no invented classes; pad = ignore
        assert set(np.unique(out["depth"])) <= {0.0, 3.0, 10.0}  # nearest: no invented depths; pad = unknown
        assert ((out["label"] == 255) == (out["depth"] == 0)).all()
        marker = np.argwhere(out["label"] == 7)
        if len(marker) == 0:
            continue
        seen += 1
        vv, uu = marker.mean(axis=0)
        K2 = out["K"]
        assert (out["depth"][out["label"] == 7] == 3.0).all()
        # the marker lies where K' projects the point (mirrored when flipped)
        assert abs(abs(uu - K2[0, 2]) - K2[0, 0] * point[0] / point[2]) < 1.5
        assert abs(vv - (K2[1, 2] + K2[1, 1] * point[1] / point[2])) < 1.5
    assert seen >= 10


def test_photometric_changes_touch_rgb_only():
    t = JointTransform(AugmentConfig(scale=(1.0, 1.0), crop=(20, 20), flip=False, photometric=True), train=True)
    image = np.random.default_rng(0).integers(0, 255, (20, 20, 3), dtype=np.uint8)
    label = np.random.default_rng(1).integers(0, 19, (20, 20), dtype=np.uint8)
    depth = np.random.default_rng(2).uniform(1, 50, (20, 20)).astype(np.float32)
    changed = 0
    for seed in range(5):
        np.random.seed(seed)
        out = t(image, label, depth, TINY_K)
        np.testing.assert_array_equal(out["label"], label)
        np.testing.assert_array_equal(out["depth"], depth)
        changed += not np.array_equal(out["image"], image)
    assert changed


def test_missing_files_are_named_with_the_command(tmp_path):
    root = make_tiny_layout(tmp_path / "d")
    (root / "depth" / "sgbm" / "000001_10.png").unlink()
    with pytest.raises(DepthsegError, match=r"000001_10\.png: depth map not found .*depthseg depth --data .* "
                                            r"--source sgbm"):
        SegmentationDataset(root, "train", "depth", "sgbm")
    (root / "semantic" / "000000_10.png").unlink()
    with pytest.raises(DepthsegError, match=r"000000_10\.png: label not found .*match-raw"):
        SegmentationDataset(root, "train", "rgb")
    with pytest.raises(DepthsegError, match="needs a depth source"):
        SegmentationDataset(root, "val", "rgbd")
    bad = tmp_path / "bad.png"
    cv2.imwrite(str(bad), np.full((4, 4), 30, np.uint8))
    with pytest.raises(DepthsegError, match="not train ids"):
        read_train_ids(bad)


def _write_cityscapes(root, split: str, city: str, n: int, size=(64, 32)) -> None:
    w, h = size
    for i in range(n):
        stem = f"{city}_{i:06d}_000019"
        for sub in ("leftImg8bit", "gtFine", "disparity", "camera"):
            (root / sub / split / city).mkdir(parents=True, exist_ok=True)
        rgb = np.full((h, w, 3), 40 * i, np.uint8)
        cv2.imwrite(str(root / "leftImg8bit" / split / city / f"{stem}_leftImg8bit.png"), rgb)
        ids = np.full((h, w), 7, np.uint8)  # road (train id 0)
        ids[: h // 2] = 26                   # car (13)
        ids[:2] = 0                          # unlabeled (255)
        cv2.imwrite(str(root / "gtFine" / split / city / f"{stem}_gtFine_labelIds.png"), ids)
        disp = np.full((h, w), 1 + 256 * 20, np.uint16)  # d = 20 px
        disp[0, 0] = 0
        disp[1, 1] = 1 + 1  # d = 1/256 px: beyond 300 m
        cv2.imwrite(str(root / "disparity" / split / city / f"{stem}_disparity.png"), disp)
        (root / "camera" / split / city / f"{stem}_camera.json").write_text(json.dumps({
            "extrinsic": {"baseline": 0.2, "pitch": 0.04, "roll": 0.0, "yaw": 0.0, "x": 1.7, "y": 0.1, "z": 1.22},
            "intrinsic": {"fx": 2000.0, "fy": 2000.0, "u0": 30.0, "v0": 15.0}}))


def test_import_cityscapes_tiny_tree(tmp_path):
    cs = tmp_path / "cityscapes"
    _write_cityscapes(cs, "train", "aachen", 2)
    _write_cityscapes(cs, "val", "lindau", 1)
    out = tmp_path / "cs"
    assert cli.main(["import-cityscapes", "--root", str(cs), "--out", str(out)]) == 0
    layout = DatasetLayout(out)
    assert layout.read_split("train") == ["aachen_000000_000019", "aachen_000001_000019"]
    assert layout.read_split("val") == ["lindau_000000_000019"]
    fid = "lindau_000000_000019"
    labels = read_train_ids(layout.semantic(fid))
    assert labels[-1, 0] == 0 and labels[5, 0] == 13 and labels[0, 0] == 255
    calib = layout.read_calib(fid)
    assert calib["image_size"] == [64, 32] and calib["baseline"] == 0.2 and calib["camera_height"] == 1.22
    depth = read_depth_png(layout.depth("cityscapes", fid))
    np.testing.assert_allclose(depth[5, 5], 2000 * 0.2 / 20, atol=1 / 256)
    assert depth[0, 0] == 0 and depth[1, 1] == 0  # invalid, and beyond 300 m
    assert (out / "depth" / "cityscapes" / "source.json").is_file() and (out / "manifest.json").is_file()
    # the dataset reads it as any other
    s = SegmentationDataset(out, "train", "rgbd", "cityscapes", DepthEncoding(name="hha"),
                            AugmentConfig(val_size=(0, 0)))[0]
    assert s["rgb"].shape == (3, 32, 64) and s["depth"].shape == (3, 32, 64)
    # refuses to overwrite without --overwrite; resizes with --width
    assert cli.main(["import-cityscapes", "--root", str(cs), "--out", str(out)]) == 2
    assert cli.main(["import-cityscapes", "--root", str(cs), "--out", str(out), "--overwrite", "--width", "32"]) == 0
    calib = DatasetLayout(out).read_calib(fid)
    assert calib["image_size"] == [32, 16] and calib["K"][0][0] == 1000.0


def test_import_cityscapes_missing_file_names_it(tmp_path, capsys):
    cs = tmp_path / "cityscapes"
    _write_cityscapes(cs, "train", "aachen", 1)
    _write_cityscapes(cs, "val", "lindau", 1)
    (cs / "camera" / "val" / "lindau" / "lindau_000000_000019_camera.json").unlink()
    assert cli.main(["import-cityscapes", "--root", str(cs), "--out", str(tmp_path / "cs")]) == 2
    assert "lindau_000000_000019_camera.json: camera not found" in capsys.readouterr().err
    assert not (tmp_path / "cs").exists()
