"""match-raw's validation drives: --val-drives, --split-by dc (KITTI Depth Completion's validation drives first),
splits/val_drives.txt and --folds, on the tiny synthetic tree of test_match_raw (three matched frames, one in each
of drives 0001, 0002 and 0003)."""

from __future__ import annotations

import json
import shutil

import pytest

from depthseg.cli import main
from depthseg.data.layout import DatasetLayout
from depthseg.errors import DepthsegError

from .synth_fixtures import tiny_world  # noqa: F401
from .test_match_raw import FRAME, _link_frame, args_for, build_tree, synthetic_source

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


def test_a_three_part_ratio_writes_a_drive_disjoint_test_split(tree, tmp_path, capsys):
    from depthseg.completion.data import training_frames

    out = tmp_path / "rgbd"
    assert main(args_for(tree, out, "--ratio", "1:1:1")) == 0
    layout = DatasetLayout(out)
    train, val, held_out = _split(out)
    test, test_drives = layout.read_split("test"), layout.read_test_drives()
    drive_of = {v: k for k, v in FRAME_OF.items()}
    assert len(train) == len(val) == len(test) == 1 and sorted(train + val + test) == sorted(FRAME_OF.values())
    assert test_drives == [drive_of[test[0]]]
    assert held_out == sorted([drive_of[val[0]], *test_drives])  # val_drives.txt: every held-out drive
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["summary"]["test"] == 1 and manifest["splits"]["test_drives"] == test_drives
    assert manifest["splits"]["val_drives"] == held_out and manifest["options"]["ratio"] == "1:1:1"
    assert {f["split"] for f in manifest["frames"] if f["id"] in test} == {"test"}
    printed = capsys.readouterr().out
    assert "train 1, val 1, test 1 (1.00:1:1.00)" in printed
    assert f"test drives (1, in splits/test_drives.txt): {test_drives[0]}" in printed
    assert "held-out drives (val and test, 2, in splits/val_drives.txt" in printed
    # depth-network training leaves out the test drives as well as the val drives
    layout.split_file("all").write_text("".join(f"{f}\n" for f in sorted(FRAME_OF.values())))
    assert training_frames(layout, "all") == (train, 2)
    assert training_frames(layout, "train") == (train, 0)


def test_a_two_part_ratio_writes_no_test_split(tree, tmp_path, capsys):
    out = tmp_path / "rgbd"
    assert main(args_for(tree, out, "--ratio", "2:1")) == 0
    layout = DatasetLayout(out)
    assert not layout.split_file("test").exists() and not layout.test_drives_file.exists()
    assert "test" not in json.loads((out / "manifest.json").read_text())["summary"]
    assert ", test" not in capsys.readouterr().out
    with pytest.raises(DepthsegError, match="test.txt: split file not found .*--ratio TRAIN:VAL:TEST"):
        layout.read_split("test")
    with pytest.raises(DepthsegError, match="test_drives.txt: test drive list not found"):
        layout.read_test_drives()


@pytest.mark.parametrize("ratio, message", [
    ("6:1:x", "--ratio '6:1:x': expected TRAIN:VAL or TRAIN:VAL:TEST with whole numbers"),
    ("6:1:2:3", "--ratio '6:1:2:3': expected TRAIN:VAL or TRAIN:VAL:TEST with whole numbers"),
    ("6:1:-2", "--ratio '6:1:-2': train part must be positive and the other parts not negative"),
])
def test_bad_ratios_are_one_line_errors(tree, tmp_path, capsys, ratio, message):
    assert main(args_for(tree, tmp_path / "bad", "--ratio", ratio)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and not (tmp_path / "bad").exists()


def test_three_splits_need_three_drives(tree, tmp_path, capsys):
    mapping = tree["mapping"]
    mapping.write_text(mapping.read_text().replace(f"2011_09_26 {D3} 0000000007", ""))
    assert main(args_for(tree, tmp_path / "few", "--ratio", "6:1:2")) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.endswith("--ratio 6:1:2: train, val and test need at least 3 drives with matched frames, found 2")
    assert not (tmp_path / "few").exists() and not list(tmp_path.glob(".few*"))
    assert main(args_for(tree, tmp_path / "frames", "--ratio", "6:1:2", "--split-by", "frame")) == 2
    assert "--ratio 6:1:2: the val and test splits would be empty (train 2, val 0, test 0 frames); 3 splits need " \
           "more frames" in capsys.readouterr().err
    assert main(args_for(tree, tmp_path / "noval", "--ratio", "1:0:1")) == 0  # two splits: two drives do
    assert len(DatasetLayout(tmp_path / "noval").read_split("test")) == 1


def test_test_split_with_named_drives_dc_frames_and_folds(tree, tmp_path, capsys):
    out = tmp_path / "named"
    assert main(args_for(tree, out, "--test-drives", "2011_09_26_drive_0003", "--val-drives", D1)) == 0
    train, val, held_out = _split(out)
    assert (train, val, DatasetLayout(out).read_split("test")) == ([FRAME_OF[D2]], [FRAME_OF[D1]], [FRAME_OF[D3]])
    assert held_out == [D1, D3] and DatasetLayout(out).read_test_drives() == [D3]
    assert "split by --val-drives (1 named), --test-drives (1 named): train 1, val 1, test 1" in capsys.readouterr().out
    assert main(args_for(tree, tmp_path / "a", "--test-drives", D3, "--ratio", "6:1:2")) == 2
    assert "--test-drives names the test drives itself; give --ratio TRAIN:VAL, not 6:1:2" in capsys.readouterr().err
    assert main(args_for(tree, tmp_path / "b", "--test-drives", D3, "--val-drives", D3)) == 2
    assert "also named by --val-drives" in capsys.readouterr().err
    assert main(args_for(tree, tmp_path / "c", "--test-drives", D3, "--split-by", "frame")) == 2
    assert "--test-drives names the test drives itself; it does not combine with --split-by frame" in \
        capsys.readouterr().err
    # dc: the published list's drive 0002 goes to val first, test comes from the other two
    out = tmp_path / "dc"
    assert main(args_for(tree, out, "--split-by", "dc", "--ratio", "1:1:1")) == 0
    assert _split(out)[1] == [FRAME_OF[D2]] and DatasetLayout(out).read_test_drives() in ([D1], [D3])
    # frame: a three-way random frame split
    out = tmp_path / "frame"
    assert main(args_for(tree, out, "--split-by", "frame", "--ratio", "1:1:1")) == 0
    train, val, _ = _split(out)
    assert len(train) == len(val) == len(DatasetLayout(out).read_split("test")) == 1
    # folds: over the train drives only (one here, so no two folds)
    assert main(args_for(tree, tmp_path / "f2", "--ratio", "1:1:1", "--folds", "2")) == 2
    assert "--folds 2: only 1 training drive(s) have frames, so at most 1 folds" in capsys.readouterr().err


def _add_drives(tree, drives):
    """Append one matched frame of each of ``drives`` to the tree (mapping lines 13, 14, ...); their ids."""
    src = tree["source"]
    sem = tree["semantics"] / "training"
    lines = tree["mapping"].read_text().splitlines()
    ids = []
    for drive in drives:
        _link_frame(src.drive, tree["raw"] / "2011_09_26" / drive, "0000000005")
        fid = f"{len(lines):06d}_10"
        shutil.copyfile(src.drive / "image_02" / "data" / FRAME, sem / "image_2" / f"{fid}.png")
        shutil.copyfile(src.label, sem / "semantic" / f"{fid}.png")
        lines.append(f"2011_09_26 {drive} 0000000005")
        ids.append(fid)
    tree["mapping"].write_text("\n".join(lines) + "\n")
    return ids


def test_with_a_test_split_the_folds_partition_the_train_drives_only(tree, tmp_path, capsys):
    from depthseg.completion.data import training_frames

    D4, D6 = "2011_09_26_drive_0004_sync", "2011_09_26_drive_0006_sync"
    frame_of = {**FRAME_OF, **dict(zip((D4, D6), _add_drives(tree, (D4, D6))))}
    out = tmp_path / "rgbd"
    assert main(args_for(tree, out, "--val-drives", D2, "--test-drives", D3, "--folds", "3")) == 0
    layout = DatasetLayout(out)
    train = layout.read_split("train")
    assert train == sorted(frame_of[d] for d in (D1, D4, D6))
    fold_drives = []
    for k in range(3):
        fold_train, fold_val = layout.read_split(f"fold_{k}/train"), layout.read_split(f"fold_{k}/val")
        drives = layout.fold_split_file(k, "val_drives").read_text().split()
        assert fold_val == [frame_of[drives[0]]] and fold_train == sorted(set(train) - set(fold_val))
        assert training_frames(layout, f"fold_{k}/train") == (fold_train, 0)  # no held-out drive in it
        fold_drives += drives
    assert sorted(fold_drives) == [D1, D4, D6]  # every training drive in one fold's val; no val or test drive
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["splits"]["folds_over"] == "train" and len(manifest["splits"]["folds"]) == 3
    printed = capsys.readouterr().out
    assert "fold_2: train 2, val 1 (1 drives)" in printed and "the folds split the train drives only" in printed
    # a three-part ratio as well; and without a test split the folds still cover train and val
    out = tmp_path / "ratio"
    assert main(args_for(tree, out, "--ratio", "2:1:1", "--folds", "2")) == 0
    layout = DatasetLayout(out)
    folds = [layout.read_split(f"fold_{k}/val") for k in range(2)]
    assert sorted(folds[0] + folds[1]) == layout.read_split("train")
    assert not set(folds[0] + folds[1]) & set(layout.read_split("val") + layout.read_split("test"))
    out = tmp_path / "notest"
    assert main(args_for(tree, out, "--val-drives", D2, "--folds", "5")) == 0
    layout = DatasetLayout(out)
    assert sorted(f for k in range(5) for f in layout.read_split(f"fold_{k}/val")) == sorted(frame_of.values())
    assert json.loads((out / "manifest.json").read_text())["splits"]["folds_over"] == "train+val"
