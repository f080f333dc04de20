"""The pick source: one folder assembled from several, each frame's map from the first folder that holds one
(cross-fitted SCADC depth), its provenance record and confidence maps; and the fold splits it is used with."""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest
import torch

from depthseg.cli import main
from depthseg.data.layout import DatasetLayout
from depthseg.depth.picked import read_picked
from depthseg.depth.registry import build_source
from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_png
from depthseg.io.depth_png import read_depth_png, write_depth_png
from tests.seg_fixtures import TINY_H, TINY_W, make_tiny_layout

IDS = [f"{i:06d}_10" for i in range(6)]  # make_tiny_layout(n_train=4, n_val=2): 0..3 train, 4 and 5 val
HOLDS = {"a": IDS[:2], "b": IDS[1:4], "full": IDS}  # pick:a,b,full takes 0, 1 from a; 2, 3 from b; 4, 5 from full
VALUE = {"a": 1.0, "b": 2.0, "full": 3.0}


@pytest.fixture()
def layout(tmp_path):
    """The tiny layout with folders a, b and full (a constant map each) and their confidence maps."""
    layout = DatasetLayout(make_tiny_layout(tmp_path / "d", n_train=4, n_val=2))
    for folder, ids in HOLDS.items():
        for i, fid in enumerate(ids):
            write_depth_png(layout.depth(folder, fid), np.full((TINY_H, TINY_W), VALUE[folder], np.float32))
            atomic_write_png(layout.root / "depth" / f"{folder}-confidence" / f"{fid}.png",
                             np.full((TINY_H, TINY_W), 1000 * VALUE[folder] + i, np.uint16))
    return layout


def _source_of(layout, name, fid):
    """Which folder's constant the frame's map in ``name`` holds."""
    value = float(read_depth_png(layout.depth(name, fid))[0, 0])
    return next(f for f, v in VALUE.items() if v == value)


def test_the_first_folder_that_holds_a_frame_gives_its_map(layout, capsys):
    assert main(["depth", "--data", str(layout.root), "--source", "pick:a,b,full"]) == 0
    assert "depth pick-a-b-full: 6 written" in capsys.readouterr().out
    expected = {fid: next(f for f in HOLDS if fid in HOLDS[f]) for fid in IDS}
    assert {fid: _source_of(layout, "pick-a-b-full", fid) for fid in IDS} == expected
    np.testing.assert_array_equal(read_depth_png(layout.depth("pick-a-b-full", IDS[2])),
                                  read_depth_png(layout.depth("b", IDS[2])))  # copied exactly
    folder = layout.root / "depth" / "pick-a-b-full"
    assert json.loads((folder / "source.json").read_text())["folders"] == ["a", "b", "full"]
    record = json.loads((folder / "picked.json").read_text())
    assert record["frames"] == expected and record["counts"] == {"a": 2, "b": 2, "full": 2}
    assert read_picked(layout, "pick-a-b-full") == expected
    # confidence: every chosen folder has them, so they are copied byte for byte
    for fid, f in expected.items():
        assert (layout.root / "depth" / "pick-a-b-full-confidence" / f"{fid}.png").read_bytes() == \
            (layout.root / "depth" / f"{f}-confidence" / f"{fid}.png").read_bytes()
    # a rerun keeps the maps and the record
    assert main(["depth", "--data", str(layout.root), "--source", "pick:a,b,full"]) == 0
    assert "0 written, 6 kept" in capsys.readouterr().out
    assert json.loads((folder / "picked.json").read_text()) == record


def test_a_frame_no_folder_holds_is_a_one_line_error(layout, capsys):
    assert main(["depth", "--data", str(layout.root), "--source", "pick:a,b"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f"frame {IDS[4]} has a map in none of a, b (source 'pick-a-b'; 2 of 6 frames lack one)" in err
    assert not (layout.root / "depth" / "pick-a-b").exists()  # nothing written
    # the frames they cover can be picked on their own
    assert main(["depth", "--data", str(layout.root), "--source", "pick:a,b", "--split", "train"]) == 0
    assert sorted(read_picked(layout, "pick-a-b")) == IDS[:4]
    assert main(["depth", "--data", str(layout.root), "--source", "pick:a,nope"]) == 2
    assert "depth/nope: folder not found, needed by source 'pick-a-nope'" in capsys.readouterr().err


def test_a_picked_map_of_another_size_is_a_one_line_error(layout, capsys):
    write_depth_png(layout.depth("b", IDS[2]), np.ones((5, 8), np.float32))
    assert main(["depth", "--data", str(layout.root), "--source", "pick:a,b,full"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{layout.depth('b', IDS[2])}: size 8x5 differs from frame {IDS[2]}'s " in err


def test_names_and_refusals(layout, capsys):
    assert build_source("pick:a,b,full,name=xfit").name == "xfit"
    assert build_source("pick:a, b").folders == ("a", "b")
    assert main(["depth", "--data", str(layout.root), "--source", "pick:b,full", "--name", "xfit"]) == 0
    assert {fid: _source_of(layout, "xfit", fid) for fid in IDS} == \
        dict(zip(IDS, ["full", "b", "b", "b", "full", "full"]))
    for spec, message in [("pick", "name the folders to pick from"), ("pick:a,,b", "an empty item"),
                          ("pick:a,a", "folder 'a' listed twice"), ("pick:a,b,name=a", "output folder 'a' is one"),
                          ("pick:a/../b", "pick: folder 'a/../b'"), ("pick:a,seed=1", "unknown option(s) seed")]:
        with pytest.raises(DepthsegError, match=re.escape(message)):
            build_source(spec)


def test_confidence_is_copied_only_when_every_picked_folder_has_it(layout):
    for fid in HOLDS["b"]:
        (layout.root / "depth" / "b-confidence" / f"{fid}.png").unlink()
    assert main(["depth", "--data", str(layout.root), "--source", "pick:a,b,full"]) == 0
    assert not (layout.root / "depth" / "pick-a-b-full-confidence").exists()
    assert main(["depth", "--data", str(layout.root), "--source", "pick:a,full"]) == 0  # b not used: copied
    assert len(list((layout.root / "depth" / "pick-a-full-confidence").glob("*.png"))) == 6


def test_shards_and_workers_record_every_frame(layout):
    for k in (1, 2):
        assert main(["depth", "--data", str(layout.root), "--source", "pick:a,b,full", "--shard", f"{k}/2"]) == 0
    assert len(read_picked(layout, "pick-a-b-full")) == 6
    assert main(["depth", "--data", str(layout.root), "--source", "pick:a,b,full,name=w", "--workers", "2"]) == 0
    assert read_picked(layout, "w") == read_picked(layout, "pick-a-b-full")


def test_depth_takes_fold_splits(layout, capsys):
    fold = layout.root / "splits" / "fold_0"
    fold.mkdir()
    (fold / "val.txt").write_text(f"{IDS[0]}\n{IDS[1]}\n")
    data = ["depth", "--data", str(layout.root), "--source", "pick:full"]
    assert main([*data, "--split", "fold_0/val"]) == 0
    assert sorted(p.stem for p in (layout.root / "depth" / "pick-full").glob("*.png")) == IDS[:2]
    assert "2 written" in capsys.readouterr().out
    assert main([*data, "--split", "fold_1/val"]) == 2
    assert "fold_1/val.txt: split file not found (match-raw --folds K writes" in capsys.readouterr().err
    assert main([*data, "--split", "fold_0/../x"]) == 2
    assert "--split 'fold_0/../x': expected train, val, test, fold_<k>/train or fold_<k>/val" in \
        capsys.readouterr().err


def _checkpoint(path, root, bias):
    """A tiny SCADC checkpoint whose heads' bias sets its output apart from the others'."""
    from depthseg.completion.task import ScadcTrainConfig
    from depthseg.engine.config import TrainConfig
    from scadc import build_scadc
    from tests.test_scadc_completion import TINY, data_config

    cfg = ScadcTrainConfig(train=TrainConfig(), model=TINY, data=data_config(root, resize=(32, 48), crop=(32, 48)))
    torch.manual_seed(0)
    model = build_scadc(TINY)
    with torch.no_grad():
        for head in model.heads:
            head[-1].bias.fill_(bias)
    torch.save({"model": model.state_dict(), "config": json.loads(json.dumps(dataclasses.asdict(cfg))), "step": 1},
               path)
    return path


def test_cross_fitted_scadc_end_to_end(tmp_path, capsys):
    """Two drive folds of the training drives, a SCADC for each and one for all: the training frames get the maps
    of the model that did not train on their drive, the val frames the full model's, with confidence."""
    from depthseg.completion.data import ScadcFrames, training_frames
    from depthseg.depth.confidence import report_confidence
    from tests.test_scadc_completion import data_config, make_dataset

    root = tmp_path / "data"
    drives = [f"2011_09_26_drive_000{i}_sync" for i in (1, 2, 3)]
    ids = make_dataset(root, drives=drives, per_drive=2)  # val: drives 2 and 3; make drive 2 a training drive
    layout = DatasetLayout(root)
    d0, d1, val = ids["train"], ids["val"][:2], ids["val"][2:]
    (root / "splits" / "train.txt").write_text("".join(f"{f}\n" for f in d0 + d1))
    (root / "splits" / "val.txt").write_text("".join(f"{f}\n" for f in val))
    (root / "splits" / "val_drives.txt").write_text(f"{drives[2]}\n")
    for k, (out, into) in enumerate(((d0, d1), (d1, d0))):  # fold k's val: its drive; its train: the other
        (root / "splits" / f"fold_{k}").mkdir()
        (root / "splits" / f"fold_{k}" / "val.txt").write_text("".join(f"{f}\n" for f in out))
        (root / "splits" / f"fold_{k}" / "train.txt").write_text("".join(f"{f}\n" for f in into))
    assert training_frames(layout, "fold_0/train") == (d1, 0)
    assert len(ScadcFrames(data_config(root, train_split="fold_0/train"), "fold_0/train", train=True)) == len(d1)
    ckpt = {name: _checkpoint(tmp_path / f"{name}.pt", root, bias) for name, bias in
            (("fold0", 0.5), ("fold1", 1.0), ("full", 1.5))}
    data = ["depth", "--data", str(root)]
    for k in (0, 1):
        assert main([*data, "--split", f"fold_{k}/val", "--source",
                     f"scadc:checkpoint={ckpt[f'fold{k}']},name=scadc-fold{k}"]) == 0
    assert main([*data, "--source", f"scadc:checkpoint={ckpt['full']}"]) == 0
    assert main([*data, "--source", "pick:scadc-fold0,scadc-fold1,scadc,name=scadc-xfit"]) == 0
    capsys.readouterr()
    expected = {**dict.fromkeys(d0, "scadc-fold0"), **dict.fromkeys(d1, "scadc-fold1"), **dict.fromkeys(val, "scadc")}
    assert read_picked(layout, "scadc-xfit") == expected
    for fid, folder in expected.items():
        np.testing.assert_array_equal(read_depth_png(layout.depth("scadc-xfit", fid)),
                                      read_depth_png(layout.depth(folder, fid)))
        assert (root / "depth" / "scadc-xfit-confidence" / f"{fid}.png").read_bytes() == \
            (root / "depth" / f"{folder}-confidence" / f"{fid}.png").read_bytes()
    assert not np.array_equal(read_depth_png(layout.depth("scadc-xfit", d0[0])),
                              read_depth_png(layout.depth("scadc", d0[0])))  # not the in-sample map
    summary = report_confidence(layout, ["scadc-xfit", "scadc"], val, None)
    assert summary["scadc-xfit"] == summary["scadc"]  # the val frames' maps are the full model's
