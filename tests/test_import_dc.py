"""import-dc on the tiny synthetic world (always runs) and on a Depth Completion tree built from the genuine
sample frame (skipped without ../shared): layout, links, splits, selection, bad input."""

from __future__ import annotations

import errno
import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from depthseg.cli import main
from depthseg.data.layout import DatasetLayout
from depthseg.geometry.projection import project_velodyne
from depthseg.io import read_raw_calib, read_velodyne_bin
from depthseg.io.depth_png import read_depth_png, write_depth_png

from .synth_fixtures import TINY_SIZE, tiny_world  # noqa: F401

D1, D2 = "2011_09_26_drive_0001_sync", "2011_09_26_drive_0002_sync"
ID = f"{D1}_0000000005"


@pytest.fixture
def world(tiny_world, tmp_path):  # noqa: F811
    """A private copy of the tiny world (tests break its files): drive 0001 is DC train, 0002 DC val."""
    dst = tmp_path / "world"
    shutil.copytree(tiny_world, dst)
    return dst


def dc_args(world: Path, out: Path, *extra: str) -> list[str]:
    return ["import-dc", "--velodyne", str(world / "data_depth_velodyne"), "--annotated",
            str(world / "data_depth_annotated"), "--raw", str(world / "raw"), "--out", str(out), *extra]


def velo(world: Path, split: str, drive: str, frame: str, cam: int = 2, kind="velodyne_raw") -> Path:
    top = "data_depth_velodyne" if kind == "velodyne_raw" else "data_depth_annotated"
    return world / top / split / drive / "proj_depth" / kind / f"image_0{cam}" / f"{frame}.png"


def test_synthetic_world_imports_into_the_dataset_layout_with_hard_links(world, tmp_path, capsys):
    out = tmp_path / "dc"
    assert main(dc_args(world, out, "--dense-depth", str(world / "dense_depth"), "--right-lidar")) == 0
    printed = capsys.readouterr().out
    layout = DatasetLayout(out)
    train, val = layout.read_split("train"), layout.read_split("val")
    assert train == [f"{D1}_000000000{k}" for k in (5, 6)] and val == [f"{D2}_000000000{k}" for k in (5, 6)]
    assert layout.read_val_drives() == [D2]
    assert "imported                  4" in printed and "files: 24 hardlink" in printed
    raw = world / "raw" / "2011_09_26" / D1
    pairs = {layout.image_2(ID): raw / "image_02/data/0000000005.png",
             layout.image_3(ID): raw / "image_03/data/0000000005.png",
             layout.velodyne_raw(ID): velo(world, "train", D1, "0000000005"),
             layout.velodyne_raw(ID, right=True): velo(world, "train", D1, "0000000005", cam=3),
             layout.groundtruth(ID): velo(world, "train", D1, "0000000005", kind="groundtruth"),
             layout.dense(ID): world / "dense_depth" / D1 / "image_02" / "0000000005.png"}
    for dst, src in pairs.items():
        assert os.path.samefile(dst, src) and not dst.is_symlink(), dst  # a hard link: KITTI's bytes once
    calib = layout.read_calib(ID)
    raw_calib = read_raw_calib(world / "raw" / "2011_09_26")
    np.testing.assert_allclose(calib.K, raw_calib.K)
    assert calib.image_size == TINY_SIZE and calib.baseline == pytest.approx(raw_calib.baseline)
    assert (calib.source.date, calib.source.drive, calib.source.frame) == ("2011_09_26", D1, "0000000005")
    manifest = json.loads(layout.manifest.read_text())
    assert manifest["tool"] == "import-dc" and manifest["summary"]["imported"] == 4
    assert {f["raw"]["drive"] for f in manifest["frames"] if f["split"] == "val"} == {D2}
    # the later stages read it as any dataset
    assert main(["depth", "--data", str(out), "--source", "ipbasic", "--split", "val"]) == 0
    assert main(["evaluate-depth", "--data", str(out), "--source", "ipbasic", "--gt", "dense", "--figures", "0"]) == 0


def test_copy_copies_and_a_failed_hard_link_falls_back_to_a_symlink(world, tmp_path, monkeypatch, capsys):
    out = tmp_path / "copied"
    assert main(dc_args(world, out, "--copy")) == 0
    src = world / "raw" / "2011_09_26" / D1 / "image_02/data/0000000005.png"
    dst = DatasetLayout(out).image_2(ID)
    assert not os.path.samefile(dst, src) and dst.read_bytes() == src.read_bytes()
    assert "files: 16 copy" in capsys.readouterr().out

    def cross_device(a, b, **kw):
        raise OSError(errno.EXDEV, "Invalid cross-device link")

    monkeypatch.setattr(os, "link", cross_device)
    out = tmp_path / "linked"
    assert main(dc_args(world, out)) == 0
    dst = DatasetLayout(out).image_2(ID)
    assert dst.is_symlink() and Path(os.readlink(dst)).is_absolute() and os.path.samefile(dst, src)
    assert "files: 16 symlink" in capsys.readouterr().out


def test_bad_input_is_reported_per_frame(world, tmp_path, capsys):
    velo(world, "train", D1, "0000000005").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    gt8 = velo(world, "train", D1, "0000000006", kind="groundtruth")
    cv2.imwrite(str(gt8), np.zeros((TINY_SIZE[1], TINY_SIZE[0]), np.uint8))
    velo(world, "val", D2, "0000000006", kind="groundtruth").unlink()
    out = tmp_path / "dc"
    assert main(dc_args(world, out)) == 0
    printed = capsys.readouterr().out
    manifest = json.loads((out / "manifest.json").read_text())
    s = manifest["summary"]
    assert (s["imported"], s["missing_files"], s["bad_file"]) == (1, 1, 2)
    assert "imported                  1" in printed and "bad files                 2" in printed
    frames = {f["id"]: f for f in manifest["frames"]}
    assert "0000000005.png: not a PNG" in frames[ID]["reason"]
    assert "depth PNG must be 16-bit with one channel, got 8-bit" in frames[f"{D1}_0000000006"]["reason"]
    assert "ground truth not found (the sparse map exists)" in frames[f"{D2}_0000000006"]["reason"]
    for f in frames.values():
        assert f["outcome"] == "imported" or f["reason"] in printed
    assert DatasetLayout(out).read_split("val") == [f"{D2}_0000000005"]


def test_a_frame_that_fails_leaves_none_of_its_files_and_strict_stops(world, tmp_path, capsys):
    (world / "raw" / "2011_09_26" / D2 / "image_03" / "data" / "0000000005.png").unlink()
    out = tmp_path / "dc"
    assert main(dc_args(world, out)) == 0
    layout = DatasetLayout(out)
    bad = f"{D2}_0000000005"
    assert not any(p.stem == bad for p in out.rglob("*.png")) and not layout.calib(bad).exists()
    assert layout.read_split("val") == [f"{D2}_0000000006"]
    assert main(dc_args(world, tmp_path / "strict", "--strict")) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"depthseg import-dc: error: {bad}: ") and "raw image_03 frame not found" in err
    assert not (tmp_path / "strict").exists() and not list(tmp_path.glob(".strict*"))


def test_overwrite_rules_and_workers(world, tmp_path, capsys):
    out = tmp_path / "dc"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(dc_args(world, out)) == 2
    assert "output folder exists and is not empty; pass --overwrite" in capsys.readouterr().err
    assert main(dc_args(world, out, "--overwrite")) == 2
    assert "not a import-dc output (no manifest.json)" in capsys.readouterr().err
    (out / "notes.txt").unlink()
    assert main(dc_args(world, out)) == 0
    (out / "depth" / "sgbm").mkdir(parents=True)
    assert main(dc_args(world, out, "--overwrite", "--workers", "2")) == 0
    assert "gone with it: depth" in capsys.readouterr().out
    one = tmp_path / "one"
    assert main(dc_args(world, one)) == 0
    files = sorted(p.relative_to(one) for p in one.rglob("*") if p.is_file() and p.name != "manifest.json")
    assert files == sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file() and p.name != "manifest.json")
    for f in files:
        assert (one / f).read_bytes() == (out / f).read_bytes(), f
    assert main(dc_args(world, tmp_path / "w0", "--workers", "0")) == 2
    assert "--workers 0: must be at least 1" in capsys.readouterr().err


def test_missing_folders_and_nothing_to_import_are_errors(world, tmp_path, capsys):
    assert main(dc_args(world, tmp_path / "a", "--dense-depth", str(tmp_path / "nowhere"))) == 2
    assert "nowhere: --dense-depth folder not found" in capsys.readouterr().err
    empty = tmp_path / "empty"
    (empty / "train").mkdir(parents=True)
    args = dc_args(world, tmp_path / "b")
    args[2] = str(empty)
    args[4] = str(empty)
    assert main(args) == 2
    assert "no frame found" in capsys.readouterr().err
    shutil.rmtree(world / "raw" / "2011_09_26" / D1)
    shutil.rmtree(world / "raw" / "2011_09_26" / D2)
    assert main(dc_args(world, tmp_path / "c")) == 2
    err = capsys.readouterr().err
    assert "no frame could be imported (first problem:" in err and "raw image_02 frame not found" in err
    assert not (tmp_path / "c").exists()


def make_selection(root: Path, world: Path, crop: tuple[int, int], frames: list[tuple[str, str, int]],
                   sparse_of, gt_of) -> Path:
    """A depth_selection/val_selection_cropped folder from raw frames: image, velodyne_raw, groundtruth_depth
    (bottom-centre crops) and intrinsics (K shifted by the crop)."""
    sel = root / "depth_selection" / "val_selection_cropped"
    for sub in ("image", "velodyne_raw", "groundtruth_depth", "intrinsics"):
        (sel / sub).mkdir(parents=True)
    calib = read_raw_calib(world / "raw" / "2011_09_26")
    w, h = crop
    for drive, frame, cam in frames:
        image = cv2.imread(str(world / "raw" / "2011_09_26" / drive / f"image_0{cam}" / "data" / f"{frame}.png"))
        H, W = image.shape[:2]
        left, top = (W - w) // 2, H - h
        tag = f"{frame}_image_0{cam}"
        cv2.imwrite(str(sel / "image" / f"{drive}_image_{tag}.png"), image[top:, left:left + w])
        write_depth_png(sel / "velodyne_raw" / f"{drive}_velodyne_raw_{tag}.png",
                        sparse_of(drive, frame, cam)[top:, left:left + w])
        write_depth_png(sel / "groundtruth_depth" / f"{drive}_groundtruth_depth_{tag}.png",
                        gt_of(drive, frame, cam)[top:, left:left + w])
        K = (calib.P2 if cam == 2 else calib.P3)[:, :3].copy()
        K[0, 2] -= left
        K[1, 2] -= top
        (sel / "intrinsics" / f"{drive}_image_{tag}.txt").write_text(" ".join(f"{v:.6f}" for v in K.ravel()) + "\n")
    return sel


def test_selection_forms_val_with_its_own_intrinsics(world, tmp_path, capsys):
    def sparse(drive, frame, cam):
        return read_depth_png(velo(world, "val", drive, frame, cam))

    def gt(drive, frame, cam):
        return read_depth_png(velo(world, "val", drive, frame, cam, kind="groundtruth"))

    sel = make_selection(tmp_path, world, (300, 80), [(D2, "0000000005", 2), (D2, "0000000006", 3),
                                                      (D2, "0000000006", 2)], sparse, gt)
    bad_k = sel / "intrinsics" / f"{D2}_image_0000000006_image_02.txt"
    bad_k.write_text(bad_k.read_text().replace(bad_k.read_text().split()[2], "1.0", 1))
    out = tmp_path / "dc"
    assert main(dc_args(world, out, "--selection", str(sel), "--dense-depth", str(world / "dense_depth"))) == 0
    layout = DatasetLayout(out)
    sid, sid3 = f"{D2}_0000000005", f"{D2}_0000000006_image_03"
    assert layout.read_split("val") == [sid, sid3] and len(layout.read_split("train")) == 2
    frames = {f["id"]: f for f in json.loads(layout.manifest.read_text())["frames"]}
    assert "K differs from the raw calibration cropped at (10, 16)" in frames[f"{D2}_0000000006"]["reason"]
    calib = layout.read_calib(sid)
    assert calib.image_size == (300, 80) and calib.source.details["crop"] == [10, 16, 300, 80]
    full = read_raw_calib(world / "raw" / "2011_09_26")
    assert calib.K[0, 2] == pytest.approx(full.K[0, 2] - 10, abs=1e-5)
    assert calib.baseline == pytest.approx(full.baseline)
    right = cv2.imread(str(layout.image_3(sid)))
    raw_right = cv2.imread(str(world / "raw" / "2011_09_26" / D2 / "image_03" / "data" / "0000000005.png"))
    assert np.array_equal(right, raw_right[16:, 10:310])
    assert os.path.samefile(layout.image_2(sid), sel / "image" / f"{D2}_image_0000000005_image_02.png")
    dense = read_depth_png(layout.dense(sid))
    assert dense.shape == (80, 300)
    # a camera-3 frame: its own camera's intrinsics, no right image
    c3 = layout.read_calib(sid3)
    assert not layout.image_3(sid3).exists() and c3.P3 is None
    np.testing.assert_allclose(c3.P2[:, :3], c3.K, atol=1e-5)
    assert main(["depth", "--data", str(out), "--source", "ipbasic", "--split", "val"]) == 0


def test_kitti_sample_frame_and_its_official_crop(samples, tmp_path):
    """Depth Completion tree around the genuine drive_0001 frame 5 (stand-in maps: the scan's projection), and a
    selection crop of it checked against the official intrinsics' principal point shift (13, 23)."""
    date = samples / "raw" / "2011_09_26"
    calib = read_raw_calib(date)
    depth = project_velodyne(read_velodyne_bin(date / D1 / "velodyne_points/data/0000000005.bin"), calib,
                             (1242, 375))
    world = tmp_path / "kitti"
    (world / "raw").mkdir(parents=True)
    (world / "raw" / "2011_09_26").symlink_to(date)
    for kind in ("velodyne_raw", "groundtruth"):
        write_depth_png(velo(world, "train", D1, "0000000005", kind=kind), depth)
    out = tmp_path / "dc"
    assert main(dc_args(world, out)) == 0
    layout = DatasetLayout(out)
    assert layout.read_split("train") == [ID]
    assert layout.read_calib(ID).image_size == (1242, 375)
    assert os.path.samefile(layout.image_2(ID), date / D1 / "image_02/data/0000000005.png")

    # a selection frame of a training drive is refused (leak); of another drive (the same files here) imported
    d5 = "2011_09_26_drive_0005_sync"
    date5 = tmp_path / "w5" / "raw" / "2011_09_26"
    date5.mkdir(parents=True)
    for f in date.iterdir():
        (date5 / f.name).symlink_to(f)
    (date5 / d5).symlink_to(date / D1)
    sel = make_selection(tmp_path / "s", tmp_path / "w5", (1216, 352),
                         [(D1, "0000000005", 2), (d5, "0000000005", 2)], lambda *a: depth, lambda *a: depth)
    k = np.array([float(v) for v in sorted((sel / "intrinsics").iterdir())[0].read_text().split()]).reshape(3, 3)
    assert k[0, 2] == pytest.approx(calib.K[0, 2] - 13) and k[1, 2] == pytest.approx(calib.K[1, 2] - 23)
    out = tmp_path / "dcsel"
    args = dc_args(world, out, "--selection", str(sel))
    args[args.index("--raw") + 1] = str(tmp_path / "w5" / "raw")
    assert main(args) == 0
    layout = DatasetLayout(out)
    assert layout.read_split("val") == [f"{d5}_0000000005"] and layout.read_val_drives() == [d5]
    assert layout.read_calib(f"{d5}_0000000005").image_size == (1216, 352)
    refused = [f for f in json.loads(layout.manifest.read_text())["frames"] if f["outcome"] == "bad_file"]
    assert [(f["id"], f["split"]) for f in refused] == [(ID, "val")]
    assert f"drive {D1} is a Depth Completion train drive too" in refused[0]["reason"]


def test_holdout_drives_join_the_drives_train_depth_excludes(world, tmp_path, capsys):
    holdout = tmp_path / "seg_val_drives.txt"
    holdout.write_text(f"{D1}\n")
    out = tmp_path / "dc"
    assert main(dc_args(world, out, "--holdout-drives", str(holdout))) == 0
    layout = DatasetLayout(out)
    assert layout.read_val_drives() == sorted([D1, D2])
    from depthseg.completion.data import training_frames

    ids, excluded = training_frames(layout, "train")
    assert ids == [] and excluded == 2  # every training frame of the held-out drive is left out of training
    holdout.write_text("not a drive\n")
    assert main(dc_args(world, tmp_path / "dc2", "--holdout-drives", str(holdout))) == 2
    assert "not a drive name" in capsys.readouterr().err
