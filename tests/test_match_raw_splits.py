"""match-raw's validation drives: --val-drives, --split-by dc (KITTI Depth Completion's validation drives first),
splits/val_drives.txt and --folds, on the tiny synthetic tree of test_match_raw (three matched frames, one in each
of drives 0001, 0002 and 0003)."""

from __future__ import annotations

import json

import pytest

from depthseg.cli import main
from depthseg.data.layout import DatasetLayout

from .synth_fixtures import tiny_world  # noqa: F401
from .test_match_raw import args_for, build_tree, synthetic_source

D1, D2, D3 = (f"2011_09_26_drive_000{i}_sync" for i in (1, 2, 3))
FRAME_OF = {D1: "000001_10", D2: "000003_10", D3: "000005_10"}


@pytest.fixture
def tree(tiny_world, tmp_path):  # noqa: F811
    return build_tree(tmp_path / "kitti", synthetic_source(tiny_world))


def _split(out):
    layout = DatasetLayout(out)
    val = layout.split_file("val").read_text().split()
    return layout.split_file("train").read_text().split(), val, layout.read_val_drives()


def test_val_drives_names_the_validation_drives_exactly(tree, tmp_path, capsys):
    out = tmp_path / "rgbd"
    assert main(args_for(tree, out, "--val-drives", "2011_09_26_drive_0003,2011_09_26_drive_0002_sync")) == 0
    train, val, drives = _split(out)
    assert val == [FRAME_OF[D2], FRAME_OF[D3]] and train == [FRAME_OF[D1]] and drives == [D2, D3]
    printed = capsys.readouterr().out
    assert "split by --val-drives (2 named): train 1, val 2" in printed
    assert f"val drives (2, in splits/val_drives.txt; keep them out of any depth network's training data): " \
           f"{D2}, {D3}" in printed
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["splits"]["val_drives"] == [D2, D3] and manifest["options"]["val_drives"] == [D2, D3]


def test_val_drives_refuses_drives_the_mapping_does_not_name_and_other_split_modes(tree, tmp_path, capsys):
    assert main(args_for(tree, tmp_path / "a", "--val-drives", "2011_09_26_drive_0099")) == 2
    err = capsys.readouterr().err
    assert "--val-drives 2011_09_26_drive_0099_sync: no line of" in err and "names this drive" in err
    assert main(args_for(tree, tmp_path / "b", "--val-drives", D1, "--split-by", "frame")) == 2
    assert "does not combine with --split-by frame" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_the_default_split_writes_its_val_drives_too(tree, tmp_path):
    out = tmp_path / "rgbd"
    assert main(args_for(tree, out)) == 0
    train, val, drives = _split(out)
    drive_of = {v: k for k, v in FRAME_OF.items()}
    assert drives == sorted(drive_of[f] for f in val) and len(drives) == 1


def test_split_by_dc_takes_depth_completion_val_drives_first(tree, tmp_path, capsys):
    # without --depth-annotated: the published list, which holds drive 0002 (of the three here)
    out = tmp_path / "published"
    assert main(args_for(tree, out, "--split-by", "dc")) == 0
    assert _split(out)[1:] == ([FRAME_OF[D2]], [D2])
    assert len(json.loads((out / "manifest.json").read_text())["splits"]["dc_val_drives"]) == 13
    # with --depth-annotated: its val/ folder decides (drive 0003 here)
    annotated = tree["annotated"]
    tree["gt"].unlink()  # the fixture's stand-in is an 8-bit image
    assert main(args_for(tree, tmp_path / "noval", "--split-by", "dc", "--depth-annotated", str(annotated))) == 2
    assert "data_depth_annotated/val: KITTI Depth Completion val folder not found" in capsys.readouterr().err
    (annotated / "val" / D3).mkdir(parents=True)
    out = tmp_path / "folder"
    assert main(args_for(tree, out, "--split-by", "dc", "--depth-annotated", str(annotated))) == 0
    assert _split(out)[1:] == ([FRAME_OF[D3]], [D3])
    # 1:1 asks for 1.5 of 3 frames: one more drive joins drive 0003
    out = tmp_path / "fill"
    assert main(args_for(tree, out, "--split-by", "dc", "--depth-annotated", str(annotated), "--ratio", "1:1")) == 0
    train, val, drives = _split(out)
    assert D3 in drives and len(drives) == 2 and len(train) == 1


def test_folds_are_drive_grouped(tree, tmp_path, capsys):
    out = tmp_path / "rgbd"
    assert main(args_for(tree, out, "--folds", "3")) == 0
    layout = DatasetLayout(out)
    vals = []
    for k in range(3):
        train = layout.fold_split_file(k, "train").read_text().split()
        val = layout.fold_split_file(k, "val").read_text().split()
        drives = layout.fold_split_file(k, "val_drives").read_text().split()
        assert len(val) == 1 and len(train) == 2 and not set(train) & set(val)
        assert val == [FRAME_OF[drives[0]]]
        vals += val
    assert sorted(vals) == sorted(FRAME_OF.values())
    assert not (out / "splits" / "fold_3").exists()
    assert "fold_2: train 2, val 1 (1 drives)" in capsys.readouterr().out
    assert len(json.loads((out / "manifest.json").read_text())["splits"]["folds"]) == 3
    assert main(args_for(tree, tmp_path / "four", "--folds", "4")) == 2
    assert "--folds 4: only 3 drive(s) have frames, so at most 3 folds" in capsys.readouterr().err
    assert main(args_for(tree, tmp_path / "one", "--folds", "1")) == 2
    assert "--folds 1: needs at least 2 folds" in capsys.readouterr().err
