"""The world on disk: KITTI layout, determinism, atomic publishing, and match-raw reading it unchanged."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from depthseg import cli
from depthseg.cli.synth import parse_size
from depthseg.errors import DepthsegError
from depthseg.geometry.projection import project_velodyne
from depthseg.geometry.regions import upper_scene_mask
from depthseg.io.calibration import read_raw_calib
from depthseg.io.depth_png import read_depth_png
from depthseg.io.images import read_rgb
from depthseg.io.labels import LABELS, read_semantic
from depthseg.io.mapping import read_train_mapping
from depthseg.io.velodyne import read_velodyne_bin
from tests.synth_fixtures import TINY_ARGS, tiny_world  # noqa: F401

DATE = "2011_09_26"
DRIVES = [f"{DATE}_drive_0001_sync", f"{DATE}_drive_0002_sync"]


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_raw_layout_and_timestamps(tiny_world):  # noqa: F811
    date = tiny_world / "raw" / DATE
    assert sorted(p.name for p in date.iterdir() if p.is_dir()) == DRIVES  # the unpublished drive is absent
    for drive in DRIVES:
        d = date / drive
        for stream, ext in (("image_02", "png"), ("image_03", "png"), ("velodyne_points", "bin")):
            frames = sorted((d / stream / "data").glob(f"*.{ext}"))
            assert [p.stem for p in frames] == [f"{k:010d}" for k in range(12)]
        stamps = (d / "velodyne_points" / "timestamps.txt").read_text().splitlines()
        assert len(stamps) == 12 and stamps[0].startswith("2011-09-26 ") and len(stamps[0]) == 29
        for name in ("timestamps_start.txt", "timestamps_end.txt"):
            assert len((d / "velodyne_points" / name).read_text().splitlines()) == 12
        assert (d / "image_02" / "timestamps.txt").read_text() == (d / "velodyne_points" / "timestamps.txt").read_text()
        left = read_rgb(d / "image_02" / "data" / "0000000000.png")
        right = read_rgb(d / "image_03" / "data" / "0000000000.png")
        assert left.shape == right.shape == (96, 320, 3) and not np.array_equal(left, right)
        # the camera moves forward: consecutive frames overlap but differ
        nxt = read_rgb(d / "image_02" / "data" / "0000000001.png")
        diff = np.abs(left.astype(int) - nxt.astype(int)).mean()
        assert 0.5 < diff < 40


def test_mapping_and_semantics_frames(tiny_world):  # noqa: F811
    lines = read_train_mapping(tiny_world / "devkit" / "mapping" / "train_mapping.txt")
    semantics = tiny_world / "data_semantics" / "training"
    assert len(lines) == len(list((semantics / "image_2").glob("*.png")))
    empty = [line for line in lines if line.is_empty]
    refs = [line for line in lines if line.ref is not None]
    assert empty and refs and not any(line.error for line in lines)
    assert 0.15 < len(empty) / len(lines) < 0.45  # about 29 % as in the real devkit
    for line in refs:
        raw = tiny_world / "raw" / line.ref.date / line.ref.drive / "image_02" / "data" / f"{line.ref.frame}.png"
        assert (semantics / "image_2" / f"{line.image_id}.png").read_bytes() == raw.read_bytes()
        nxt = raw.parent / f"{int(line.ref.frame) + 1:010d}.png"  # the "_11" frame exists
        assert nxt.is_file()


def test_dense_depth_is_full_frame_and_zero_only_for_sky(tiny_world):  # noqa: F811
    drive = DRIVES[0]
    dense = read_depth_png(tiny_world / "dense_depth" / drive / "image_02" / "0000000003.png")
    lines = read_train_mapping(tiny_world / "devkit" / "mapping" / "train_mapping.txt")
    assert dense.shape == (96, 320)
    assert (dense[-1] > 0).all() and dense.max() <= 250.0
    for line in lines:
        if line.ref is not None:
            label = read_semantic(tiny_world / "data_semantics" / "training" / "semantic" / f"{line.image_id}.png")
            depth = read_depth_png(tiny_world / "dense_depth" / line.ref.drive / "image_02" / f"{line.ref.frame}.png")
            np.testing.assert_array_equal(depth == 0, label == 23)
            assert (depth[: depth.shape[0] // 4] > 0).mean() > 0.2  # the upper scene has depth too


def test_summary_file(tiny_world):  # noqa: F811
    summary = json.loads((tiny_world / "synth.json").read_text())
    assert summary["seed"] == 7 and summary["size"] == [320, 96] and len(summary["drives"]) == 2
    assert summary["lidar"]["beams"] == 64 and summary["lidar"]["max_range_m"] == 120.0
    assert [d["depth_split"] for d in summary["drives"]] == ["train", "val"]


def test_same_seed_same_bytes_other_seed_other_world(tiny_world, tmp_path):  # noqa: F811
    again = tmp_path / "again"
    assert cli.main(["synth", "--out", str(again), *TINY_ARGS, "--workers", "2"]) == 0
    assert _digest(again) == _digest(tiny_world)  # whatever the number of processes
    other = tmp_path / "other"
    args = ["--drives", "1", "--frames-per-drive", "2", "--seed", "8", "--size", "320x96"]
    assert cli.main(["synth", "--out", str(other), *args]) == 0
    a = (tiny_world / "raw" / DATE / DRIVES[0] / "image_02" / "data" / "0000000000.png").read_bytes()
    b = (other / "raw" / DATE / DRIVES[0] / "image_02" / "data" / "0000000000.png").read_bytes()
    assert a != b


def test_refuses_non_empty_out_and_overwrites_atomically(tmp_path, capsys):
    out = tmp_path / "world"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    args = ["synth", "--out", str(out), "--drives", "1", "--frames-per-drive", "2", "--size", "64x32"]
    assert cli.main(args) == 2
    assert "not empty" in capsys.readouterr().err
    assert (out / "keep.txt").is_file()
    assert cli.main([*args, "--overwrite"]) == 2  # not a synth output: never deleted
    assert "not a synth output (no synth.json)" in capsys.readouterr().err
    (out / "keep.txt").unlink()
    assert cli.main(args) == 0
    first = (out / "synth.json").read_bytes()
    assert cli.main([*args, "--seed", "3", "--overwrite"]) == 0  # an earlier world is replaced
    assert (out / "synth.json").read_bytes() != first and (out / "raw" / DATE).is_dir()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["world"]  # no staging or old folder left


def test_bad_size_is_a_user_error():
    with pytest.raises(DepthsegError):
        parse_size("1242")
    assert parse_size("1242x375") == (1242, 375)


def test_match_raw_reads_the_world_unchanged(tiny_world, tmp_path):  # noqa: F811
    out = tmp_path / "rgbd"
    argv = ["match-raw", "--semantics", str(tiny_world / "data_semantics"), "--raw", str(tiny_world / "raw"),
            "--mapping", str(tiny_world / "devkit" / "mapping" / "train_mapping.txt"), "--out", str(out),
            "--depth-annotated", str(tiny_world / "data_depth_annotated"), "--strict"]
    assert cli.main(argv) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    s = manifest["summary"]
    lines = read_train_mapping(tiny_world / "devkit" / "mapping" / "train_mapping.txt")
    assert s["matched"] == sum(line.ref is not None for line in lines) > 0
    assert s["empty_mapping"] == sum(line.is_empty for line in lines)
    assert s["missing_raw"] == s["image_mismatch"] == s["bad_file"] == 0
    for frame in manifest["frames"]:
        if frame["outcome"] != "matched":
            continue
        c = frame["checks"]
        assert c["mean_abs_diff"] == 0.0 and c["image_size"] == [320, 96]
        assert c["lidar_points"] > 20000 and 0.05 * 320 * 96 < c["lidar_pixels"] < 0.8 * 320 * 96
        assert 0.2 * 96 < c["lidar_rows"][0] and c["lidar_rows"][1] == 95
        sparse = read_depth_png(out / "velodyne_raw" / f"{frame['id']}.png")
        assert (sparse > 0).sum() == c["lidar_pixels"] and sparse.max() < 121


def test_oxts_records_follow_the_car(tiny_world):  # noqa: F811
    oxts = tiny_world / "raw" / DATE / DRIVES[0] / "oxts"
    rows = [np.array((oxts / "data" / f"{k:010d}.txt").read_text().split(), dtype=float) for k in range(12)]
    assert all(r.shape == (30,) for r in rows)
    assert len((oxts / "dataformat.txt").read_text().splitlines()) == 30
    lat, lon = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
    east = np.radians(lon - lon[0]) * 6378137.0 * np.cos(np.radians(lat[0]))
    speed = rows[0][7]  # ve: the car drives east
    np.testing.assert_allclose(np.diff(east), speed * 0.1, rtol=1e-4)
    np.testing.assert_allclose(lat, lat[0])


def test_bad_date_is_a_user_error(tmp_path, capsys):
    assert cli.main(["synth", "--out", str(tmp_path / "w"), "--date", "2011-09-26", "--size", "64x32"]) == 2
    assert "--date" in capsys.readouterr().err and not (tmp_path / "w").exists()


def test_semantics_every_1_labels_every_frame(tmp_path, capsys):
    out = tmp_path / "w"
    args = ["synth", "--out", str(out), "--drives", "2", "--frames-per-drive", "4", "--size", "96x32"]
    assert cli.main([*args, "--semantics-every", "0"]) == 2
    assert "--semantics-every must be at least 1" in capsys.readouterr().err and not out.exists()
    assert cli.main([*args, "--semantics-every", "1"]) == 0
    lines = read_train_mapping(out / "devkit" / "mapping" / "train_mapping.txt")
    refs = sorted((line.ref.drive, line.ref.frame) for line in lines if line.ref is not None)
    # every frame that has a next frame (the "_11" image), through the mapping with its empty lines
    assert refs == [(d, f"{k:010d}") for d in DRIVES for k in range(3)]
    assert sum(line.is_empty for line in lines) == round(6 * 58 / 142)
    assert len(list((out / "data_semantics" / "training" / "semantic").glob("*.png"))) == len(lines)
    summary = json.loads((out / "synth.json").read_text())
    assert summary["semantics_every"] == 1 and summary["class_shares"]["frames"] == 6


NAMES = {lab.id: lab.name for lab in LABELS}


def test_class_shares_are_those_of_the_published_semantics_frames(tiny_world, capsys):  # noqa: F811
    shares = json.loads((tiny_world / "synth.json").read_text())["class_shares"]
    calib = read_raw_calib(tiny_world / "raw" / DATE)
    counts = {"all": np.zeros(256, np.int64), "upper": np.zeros(256, np.int64)}
    refs = [line for line in read_train_mapping(tiny_world / "devkit" / "mapping" / "train_mapping.txt") if line.ref]
    for line in refs:
        label = read_semantic(tiny_world / "data_semantics" / "training" / "semantic" / f"{line.image_id}.png")
        scan = read_velodyne_bin(tiny_world / "raw" / DATE / line.ref.drive / "velodyne_points" / "data"
                                 / f"{line.ref.frame}.bin")
        upper = upper_scene_mask(project_velodyne(scan, calib, calib.image_size))
        counts["all"] += np.bincount(label.ravel(), minlength=256)
        counts["upper"] += np.bincount(label[upper], minlength=256)
    assert shares["frames"] == len(refs)
    for region, c in counts.items():
        # every class listed appears in the frames, with its share of the region's pixels
        assert set(shares[region]) == {NAMES[i] for i in np.flatnonzero(c)}
        for i in np.flatnonzero(c):
            assert abs(shares[region][NAMES[i]] - c[i] / c.sum()) < 1e-5
    # every class the world places shows in a few frames, in the upper scene several of them
    assert set(shares["all"]) >= {"road", "sidewalk", "building", "wall", "fence", "pole", "traffic light",
                                  "traffic sign", "vegetation", "terrain", "sky", "person", "rider", "car", "truck",
                                  "bus", "motorcycle", "bicycle"}
    assert sum(v >= 0.01 for v in shares["upper"].values()) >= 6


def _maps(world: Path, kind: str, drive: str, k: int) -> np.ndarray | None:
    """Frame ``k``'s ``groundtruth`` or ``velodyne_raw`` map of camera 2 (in the drive's depth split), or None."""
    for split in ("train", "val"):
        root = "data_depth_annotated" if kind == "groundtruth" else "data_depth_velodyne"
        path = world / root / split / drive / "proj_depth" / kind / "image_02" / f"{k:010d}.png"
        if path.is_file():
            return read_depth_png(path)
    return None


@pytest.fixture(scope="module")
def every_world(tmp_path_factory) -> Path:
    """The tiny world with ``--lidar-gt every``."""
    out = tmp_path_factory.mktemp("every") / "world"
    assert cli.main(["synth", "--out", str(out), *TINY_ARGS, "--lidar-gt", "every"]) == 0
    return out


def test_lidar_gt_every_gives_every_frame_kitti_like_groundtruth(every_world, tiny_world):  # noqa: F811
    n = 12
    assert json.loads((every_world / "synth.json").read_text())["lidar_gt"] == "every"
    assert json.loads((tiny_world / "synth.json").read_text())["lidar_gt"] == "kitti"
    for drive in DRIVES:
        for k in range(n):
            gt, sparse = _maps(every_world, "groundtruth", drive, k), _maps(every_world, "velodyne_raw", drive, k)
            assert gt is not None and sparse is not None, (drive, k)
            kitti_gt = _maps(tiny_world, "groundtruth", drive, k)
            if 5 <= k <= n - 6:  # KITTI's frames: the same 11 scans, the same maps
                np.testing.assert_array_equal(gt, kitti_gt)
                np.testing.assert_array_equal(sparse, _maps(tiny_world, "velodyne_raw", drive, k))
            else:
                assert kitti_gt is None
            dense = read_depth_png(every_world / "dense_depth" / drive / "image_02" / f"{k:010d}.png")
            assert (gt > 0).sum() > 0.5 * (sparse > 0).sum()
            assert not ((gt > 0) & (dense == 0)).any()  # nothing in the sky
            # nothing invented above the lidar's reach: measured up to 3.7 % of the upper scene (more for the
            # later frames of a drive), where dense depth covers 61 to 80 %
            upper = upper_scene_mask(sparse)
            assert (gt[upper] > 0).mean() < 0.05 and (dense[upper] > 0).mean() > 0.5, (drive, k)
        # the ends of a drive accumulate fewer scans: sparser ground truth than the middle
        counts = [int((_maps(every_world, "groundtruth", drive, k) > 0).sum()) for k in range(n)]
        assert counts[0] < counts[5] and counts[-1] < counts[6]


def test_lidar_gt_every_on_a_short_drive_reaches_match_raw(tmp_path, capsys):
    world, out = tmp_path / "w", tmp_path / "rgbd"
    args = ["synth", "--out", str(world), "--drives", "4", "--frames-per-drive", "6", "--size", "208x64",
            "--semantics-every", "1"]
    from depthseg.synth.world import SynthOptions, synthesize

    with pytest.raises(DepthsegError, match="--lidar-gt 'sky': expected kitti or every"):
        synthesize(SynthOptions(out=world, lidar_gt="sky"))
    assert cli.main([*args, "--lidar-gt", "every"]) == 0
    assert "note: no KITTI Depth Completion folders" not in capsys.readouterr().out
    argv = ["match-raw", "--semantics", str(world / "data_semantics"), "--raw", str(world / "raw"),
            "--mapping", str(world / "devkit" / "mapping" / "train_mapping.txt"), "--out", str(out),
            "--depth-annotated", str(world / "data_depth_annotated"), "--strict"]
    assert cli.main(argv) == 0
    frames = [f for f in json.loads((out / "manifest.json").read_text())["frames"] if f["outcome"] == "matched"]
    assert len(frames) == 4 * 5  # every frame with a next one
    assert all(f["checks"]["groundtruth"] for f in frames)
    assert sorted(p.stem for p in (out / "groundtruth").iterdir()) == sorted(f["id"] for f in frames)
