"""The shuffle control source: each frame takes the map of a frame of another drive of its own split."""

from __future__ import annotations

import json

import numpy as np
import pytest

from depthseg.cli import main
from depthseg.data.layout import DatasetLayout
from depthseg.depth.registry import build_source
from depthseg.depth.shuffled import partner_frames
from depthseg.io.depth_png import read_depth_png, write_depth_png
from tests.seg_fixtures import make_tiny_layout


def _with_drives(root, drives_of):
    """Give each frame of the tiny layout a source drive; every frame's sgbm map a constant of its own."""
    layout = DatasetLayout(root)
    for i, (fid, drive) in enumerate(sorted(drives_of.items())):
        path = layout.calib(fid)
        record = json.loads(path.read_text())
        record["source"] = {"date": "2011_09_26", "drive": drive, "frame": f"{i:010d}"}
        path.write_text(json.dumps(record))
        depth = read_depth_png(layout.depth("sgbm", fid))
        write_depth_png(layout.depth("sgbm", fid), np.where(depth > 0, 1.0 + i, 0).astype(np.float32))
    return layout


@pytest.fixture()
def shuffled_layout(tmp_path):
    root = make_tiny_layout(tmp_path / "d", n_train=5, n_val=3)
    ids = DatasetLayout(root).read_split("train") + DatasetLayout(root).read_split("val")
    drives = ["2011_09_26_drive_0001_sync"] * 2 + ["2011_09_26_drive_0002_sync"] * 2 + \
             ["2011_09_26_drive_0003_sync"] + ["2011_09_26_drive_0004_sync"] * 2 + ["2011_09_26_drive_0005_sync"]
    return _with_drives(root, dict(zip(ids, drives)))


def test_partners_come_from_another_drive_of_the_same_split(shuffled_layout):
    layout = shuffled_layout
    partners = partner_frames(layout, seed=0)
    drive = {f: layout.read_calib(f).source.drive for f in partners}
    for split in ("train", "val"):
        ids = layout.read_split(split)
        assert set(ids) <= set(partners)
        for fid in ids:
            assert partners[fid] in ids and drive[partners[fid]] != drive[fid]
    assert partner_frames(layout, seed=0) == partners  # deterministic
    assert len({partner_frames(layout, seed=s)["000000_10"] for s in range(8)}) > 1  # the seed draws the order


def test_shuffle_source_writes_the_partners_maps(shuffled_layout, capsys):
    layout = shuffled_layout
    assert main(["depth", "--data", str(layout.root), "--source", "shuffle:sgbm"]) == 0
    assert "depth shuffle-sgbm" in capsys.readouterr().out
    partners = partner_frames(layout, seed=0)
    for fid, partner in partners.items():
        np.testing.assert_array_equal(read_depth_png(layout.depth("shuffle-sgbm", fid)),
                                      read_depth_png(layout.depth("sgbm", partner)))
    assert build_source("shuffle:sgbm,seed=2").name == "shuffle-sgbm-seed-2"


def test_shuffle_refuses_a_split_of_one_drive(tmp_path, capsys):
    root = make_tiny_layout(tmp_path / "d", n_train=2, n_val=2)
    ids = DatasetLayout(root).read_split("train") + DatasetLayout(root).read_split("val")
    _with_drives(root, dict(zip(ids, ["2011_09_26_drive_0001_sync", "2011_09_26_drive_0002_sync",
                                      "2011_09_26_drive_0003_sync", "2011_09_26_drive_0003_sync"])))
    assert main(["depth", "--data", str(root), "--source", "shuffle:sgbm"]) == 2
    err = capsys.readouterr().err
    assert "val.txt: split 'val' holds frames of one drive only (2011_09_26_drive_0003_sync)" in err
    assert not (root / "depth" / "shuffle-sgbm").exists()


def test_shuffle_refuses_a_partner_map_of_another_size_in_one_line(shuffled_layout, capsys):
    layout = shuffled_layout
    partner = partner_frames(layout, seed=0)["000000_10"]
    write_depth_png(layout.depth("sgbm", partner), np.ones((5, 8), np.float32))
    assert main(["depth", "--data", str(layout.root), "--source", "shuffle:sgbm"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{layout.depth('sgbm', partner)}: size 8x5 differs from frame " in err, err
