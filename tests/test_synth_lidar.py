"""The synthetic HDL-64E: scans, their projection with the written calibration, the depth-completion maps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from depthseg.geometry.projection import project_velodyne
from depthseg.io.calibration import read_raw_calib
from depthseg.io.depth_png import encode_depth, read_depth_png
from depthseg.io.velodyne import read_velodyne_bin
from depthseg.synth.lidar import BOTTOM_ELEVATION_DEG, TOP_ELEVATION_DEG
from depthseg.synth.scene import BUS, TRUCK
from depthseg.synth.world import SynthOptions, World
from tests.synth_fixtures import tiny_world  # noqa: F401

DRIVE = "2011_09_26_drive_0001_sync"
VAL_DRIVE = "2011_09_26_drive_0002_sync"


def _scans(world: Path, drive: str = DRIVE) -> list[Path]:
    return sorted((world / "raw" / "2011_09_26" / drive / "velodyne_points" / "data").glob("*.bin"))


def test_scans_are_float32_records_in_range(tiny_world):  # noqa: F811
    paths = _scans(tiny_world)
    assert len(paths) == 12
    for path in paths[:3]:
        assert path.stat().st_size % 16 == 0
        pts = read_velodyne_bin(path)
        assert pts.dtype == np.float32 and pts.shape[1] == 4 and len(pts) > 20000
        r = np.linalg.norm(pts[:, :3], axis=1)
        assert r.max() <= 120.0 + 0.2  # no return beyond 120 m (noise included)
        assert ((pts[:, 3] >= 0) & (pts[:, 3] <= 1)).all()
        assert pts[:, 0].min() > 0  # the scan covers the view ahead


def test_scan_has_64_rings_at_the_stated_elevations(tiny_world):  # noqa: F811
    pts = read_velodyne_bin(_scans(tiny_world)[0])
    el = np.degrees(np.arctan2(pts[:, 2], np.hypot(pts[:, 0], pts[:, 1])))
    expected = np.linspace(TOP_ELEVATION_DEG, BOTTOM_ELEVATION_DEG, 64)
    ring = np.abs(el[:, None] - expected[None, :]).argmin(axis=1)
    assert np.abs(el - expected[ring]).max() < 0.01
    assert set(np.unique(ring).tolist()) == set(range(64))
    assert el.max() == pytest.approx(2.0, abs=0.01)


def test_azimuth_steps_and_coverage_of_the_camera_view(tiny_world):  # noqa: F811
    pts = read_velodyne_bin(_scans(tiny_world)[0])
    el = np.degrees(np.arctan2(pts[:, 2], np.hypot(pts[:, 0], pts[:, 1])))
    ring = pts[np.abs(el - el.min()) < 0.01]  # the bottom beam sees the road everywhere ahead
    az = np.sort(np.degrees(np.arctan2(ring[:, 1], ring[:, 0])))
    assert np.median(np.diff(az)) == pytest.approx(0.09, abs=0.005)
    calib = read_raw_calib(tiny_world / "raw" / "2011_09_26")
    width = calib.image_size[0]
    half_fov = np.degrees(np.arctan(max(calib.P2[0, 2], width - calib.P2[0, 2]) / calib.P2[0, 0]))
    assert az.min() < -half_fov and az.max() > half_fov


def test_projected_scan_is_the_written_velodyne_raw(tiny_world):  # noqa: F811
    calib = read_raw_calib(tiny_world / "raw" / "2011_09_26")
    for split, drive in (("train", DRIVE), ("val", VAL_DRIVE)):
        folder = tiny_world / "data_depth_velodyne" / split / drive / "proj_depth" / "velodyne_raw"
        frames = sorted((folder / "image_02").glob("*.png"))
        assert [p.stem for p in frames] == ["0000000005", "0000000006"]  # frames 5 .. n-6, as KITTI
        for cam in (2, 3):
            for png in sorted((folder / f"image_0{cam}").glob("*.png")):
                pts = read_velodyne_bin(tiny_world / "raw" / "2011_09_26" / drive / "velodyne_points" / "data"
                                        / f"{png.stem}.bin")
                expected = encode_depth(project_velodyne(pts, calib, calib.image_size, camera=cam)) / 256.0
                np.testing.assert_array_equal(read_depth_png(png), expected.astype(np.float32))


def test_top_rows_get_no_lidar_and_lidar_matches_dense_depth(tiny_world):  # noqa: F811
    calib = read_raw_calib(tiny_world / "raw" / "2011_09_26")
    width, height = calib.image_size
    for path in _scans(tiny_world)[:4]:
        sparse = project_velodyne(read_velodyne_bin(path), calib, (width, height))
        rows = np.flatnonzero((sparse > 0).any(axis=1))
        assert rows[0] > 0.2 * height  # the upper part of the image is above the top beam
        assert rows[-1] == height - 1
        dense = read_depth_png(tiny_world / "dense_depth" / DRIVE / "image_02" / f"{path.stem}.png")
        m = sparse > 0
        err = np.abs(sparse[m] - dense[m])
        # range noise of a few cm, plus the depth change across a pixel (at 320x96 a pixel on the road a few
        # metres ahead spans several cm of depth) and pixels where a point's footprint straddles an edge
        assert 0.003 < np.median(err) < 0.1 and np.median(err / np.maximum(dense[m], 0.1)) < 0.01
        assert np.mean(err < 0.02 * dense[m] + 0.1) > 0.9


def test_groundtruth_is_accumulated_and_only_where_lidar_reaches(tiny_world):  # noqa: F811
    root = tiny_world / "data_depth_annotated" / "train" / DRIVE / "proj_depth" / "groundtruth"
    raw = tiny_world / "data_depth_velodyne" / "train" / DRIVE / "proj_depth" / "velodyne_raw"
    for cam in (2, 3):
        for png in sorted((root / f"image_0{cam}").glob("*.png")):
            gt = read_depth_png(png)
            sparse = read_depth_png(raw / f"image_0{cam}" / png.name)
            assert (gt > 0).sum() > 1.3 * (sparse > 0).sum()  # 11 scans, not one
            # earlier scans (taken from behind) reach a little higher, as in KITTI; the top stays empty
            first_gt_row = np.flatnonzero((gt > 0).any(axis=1))[0]
            assert first_gt_row > 0.08 * gt.shape[0]
            if cam == 2:
                dense = read_depth_png(tiny_world / "dense_depth" / DRIVE / "image_02" / png.name)
                m = gt > 0
                assert np.all(np.abs(gt[m] - dense[m]) <= 0.03 * dense[m] + 0.06)


def test_tall_vehicles_reach_above_the_top_beam_at_close_range():
    world = World(SynthOptions(out=Path("unused"), size=(310, 94), frames_per_drive=20, seed=3))
    scene = world.scene(1)
    calib = world.rig.calib
    found = 0
    for k in range(0, 20, 4):
        frame = world.cameras[2].render(scene, k * 0.1)
        scan = world.lidar.scan(scene, k * 0.1, np.random.default_rng(k))
        sparse = project_velodyne(scan, calib, world.rig.size)
        tall = np.isin(frame.label, (TRUCK, BUS)) & (frame.depth > 0) & (frame.depth < 30)
        # tall-vehicle pixels above the highest lidar point of their column get no lidar at all
        has = sparse > 0
        top = np.where(has.any(axis=0), has.argmax(axis=0), frame.label.shape[0])
        rows = np.arange(frame.label.shape[0])[:, None]
        found += int((tall & (rows < top[None, :])).sum())
    assert found > 50
