"""README's KITTI walkthrough runs as written, through evaluation, on a KITTI-shaped tree built from the genuine
samples (skipped without them); and add-gt gives ground truth to a dataset matched without it, keeping depth/.

The tree (cwd of the commands): ``kitti_raw/2011_09_26`` with the genuine calibration and two drives, drive_0001
frame 5 (the genuine raw frame) and drive_0005 frame 10 (the genuine raw-style stereo pair and scan);
``data_semantics/training`` with frames 000001_10 and 000002_10 (each the raw image_02, and a genuine label);
``devkit/mapping/train_mapping.txt`` = the reconstructed 200-line mapping with line 1 pointed at drive_0001 frame 5
(most lines name drives that are not downloaded, as on a partial download); ``data_depth_annotated/{train,val}``
with stand-in ground truth (the scan's projection; KITTI's own maps are not in the samples) for the two frames,
drive_0005 being one of KITTI Depth Completion's validation drives.
"""

from __future__ import annotations

import json
import re
import shlex
import shutil
from pathlib import Path

import pytest

from depthseg.cli import main
from depthseg.geometry.projection import project_velodyne
from depthseg.io import read_raw_calib, read_velodyne_bin
from depthseg.io.depth_png import write_depth_png

from .conftest import REPO

D1, D5 = "2011_09_26_drive_0001_sync", "2011_09_26_drive_0005_sync"


def readme_walkthrough() -> list[list[str]]:
    """The ``depthseg`` commands of README's KITTI walkthrough block, continuation lines joined."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    m = re.search(r"<!-- kitti-walkthrough -->\s*```\w*\n(.*?)```", text, re.S)
    assert m, "README.md has no <!-- kitti-walkthrough --> code block"
    joined = m.group(1).replace("\\\n", " ")
    commands = [shlex.split(ln, comments=True) for ln in joined.splitlines()]
    return [c for c in commands if c]


def _frame(dst_drive: Path, frame: str, left: Path, right: Path, scan: Path) -> None:
    for cam, src in (("image_02", left), ("image_03", right)):
        (dst_drive / cam / "data").mkdir(parents=True)
        (dst_drive / cam / "data" / f"{frame}.png").symlink_to(src)
    (dst_drive / "velodyne_points" / "data").mkdir(parents=True)
    (dst_drive / "velodyne_points" / "data" / f"{frame}.bin").symlink_to(scan)


def build_kitti_tree(root: Path, samples: Path) -> Path:
    date = root / "kitti_raw" / "2011_09_26"
    date.mkdir(parents=True)
    for f in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"):
        (date / f).symlink_to(samples / "raw" / "2011_09_26" / f)
    genuine = samples / "raw" / "2011_09_26" / D1
    style = samples / "raw_style_frame"
    frames = {  # semantics id -> (split of Depth Completion, drive, frame, left, right, scan)
        "000001_10": ("train", D1, "0000000005", genuine / "image_02/data/0000000005.png",
                      genuine / "image_03/data/0000000005.png", genuine / "velodyne_points/data/0000000005.bin"),
        "000002_10": ("val", D5, "0000000010", style / "image_2/0000000001.png", style / "image_3/0000000001.png",
                      style / "velodyne/0000000001.bin"),
    }
    calib = read_raw_calib(samples / "raw" / "2011_09_26")
    sem = root / "data_semantics" / "training"
    (sem / "image_2").mkdir(parents=True)
    (sem / "semantic").mkdir()
    for fid, (split, drive, frame, left, right, scan) in frames.items():
        _frame(date / drive, frame, left, right, scan)
        shutil.copyfile(left, sem / "image_2" / f"{fid}.png")
        shutil.copyfile(samples / "semantics/training/semantic" / f"{fid}.png", sem / "semantic" / f"{fid}.png")
        gt = root / "data_depth_annotated" / split / drive / "proj_depth" / "groundtruth" / "image_02" / f"{frame}.png"
        write_depth_png(gt, project_velodyne(read_velodyne_bin(scan), calib, (1242, 375)))
    lines = (samples / "devkit_mapping" / "train_mapping_RECONSTRUCTED_from_UnFlow.txt").read_text().splitlines()
    assert lines[1] == "" and lines[2] == f"2011_09_26 {D5} 0000000010"
    lines[1] = f"2011_09_26 {D1} 0000000005"
    mapping = root / "devkit" / "mapping" / "train_mapping.txt"
    mapping.parent.mkdir(parents=True)
    mapping.write_text("\n".join(lines) + "\n")
    return root


@pytest.fixture
def kitti_tree(samples, tmp_path, monkeypatch):
    root = build_kitti_tree(tmp_path / "kitti", samples)
    monkeypatch.chdir(root)
    return root


def test_readme_walkthrough_runs_as_written_through_evaluation(kitti_tree, capsys):
    commands = readme_walkthrough()
    assert [c[:2] for c in commands] == [["depthseg", "match-raw"], ["depthseg", "depth"], ["depthseg", "depth"],
                                         ["depthseg", "evaluate-depth"]]
    for c in commands:
        assert main(c[1:]) == 0, (c, capsys.readouterr().err)
    printed = capsys.readouterr().out
    data = kitti_tree / "kitti_rgbd"
    manifest = json.loads((data / "manifest.json").read_text())
    assert manifest["summary"]["matched"] == 2
    assert (data / "splits" / "val.txt").read_text().split() == ["000002_10"]
    assert (data / "splits" / "val_drives.txt").read_text().split() == [D5]
    assert sorted(p.name for p in (data / "groundtruth").iterdir()) == ["000001_10.png", "000002_10.png"]
    metrics = json.loads((data / "eval" / "depth" / "val-groundtruth" / "metrics.json").read_text())
    assert metrics["frames"] == ["000002_10"] and set(metrics["sources"]) == {"sgbm", "ipbasic"}
    assert "sgbm" in printed and "ipbasic" in printed


def test_add_gt_gives_ground_truth_to_a_dataset_matched_without_it_and_keeps_depth(kitti_tree, capsys):
    match = next(c for c in readme_walkthrough() if c[1] == "match-raw")
    i = match.index("--depth-annotated")
    no_gt = match[1:i] + match[i + 2:]  # the walkthrough as it was before --depth-annotated
    assert main(no_gt) == 0 and not (kitti_tree / "kitti_rgbd" / "groundtruth").exists()
    assert main(["depth", "--data", "kitti_rgbd", "--source", "ipbasic"]) == 0
    depth_map = kitti_tree / "kitti_rgbd" / "depth" / "ipbasic" / "000002_10.png"
    before = depth_map.read_bytes()
    capsys.readouterr()
    evaluate = ["evaluate-depth", "--data", "kitti_rgbd", "--source", "ipbasic", "--figures", "0"]
    assert main(evaluate) == 2
    err = capsys.readouterr().err
    assert "kitti_rgbd/groundtruth does not exist" in err
    assert "depthseg add-gt --data kitti_rgbd --depth-annotated <data_depth_annotated>" in err
    assert "or match with --depth-annotated" in err

    assert main(["add-gt", "--data", "kitti_rgbd", "--depth-annotated", "data_depth_annotated"]) == 0
    assert "add-gt groundtruth: 2 maps written to kitti_rgbd/groundtruth, 0 frames without one" in \
        capsys.readouterr().out
    assert depth_map.read_bytes() == before
    manifest = json.loads((kitti_tree / "kitti_rgbd" / "manifest.json").read_text())
    assert manifest["added"][0]["kind"] == "groundtruth" and manifest["added"][0]["written"] == 2
    frame = next(f for f in manifest["frames"] if f["id"] == "000002_10")
    assert frame["checks"]["groundtruth"] is True and frame["checks"]["groundtruth_pixels"] > 10000
    assert main(evaluate) == 0

    # never silently replaced; --overwrite replaces groundtruth/ only
    assert main(["add-gt", "--data", "kitti_rgbd", "--depth-annotated", "data_depth_annotated"]) == 2
    assert "groundtruth: output folder exists and is not empty; pass --overwrite" in capsys.readouterr().err
    assert main(["add-gt", "--data", "kitti_rgbd", "--depth-annotated", "data_depth_annotated", "--overwrite"]) == 0
    assert "(replacing the earlier ones)" in capsys.readouterr().out
    assert depth_map.read_bytes() == before
    assert not list((kitti_tree / "kitti_rgbd").glob(".groundtruth*"))


def test_add_gt_refuses_what_it_cannot_use(kitti_tree, tmp_path, capsys):
    assert main(["add-gt", "--data", str(tmp_path), "--depth-annotated", "data_depth_annotated"]) == 2
    assert "manifest.json: not found (is" in capsys.readouterr().err
    match = next(c for c in readme_walkthrough() if c[1] == "match-raw")
    i = match.index("--depth-annotated")
    assert main(match[1:i] + match[i + 2:]) == 0
    assert main(["add-gt", "--data", "kitti_rgbd"]) == 2
    assert "nothing to add" in capsys.readouterr().err
    assert main(["add-gt", "--data", "kitti_rgbd", "--depth-annotated", "nowhere"]) == 2
    assert "nowhere: --depth-annotated folder not found" in capsys.readouterr().err
    assert main(["add-gt", "--data", "kitti_rgbd", "--dense-depth", "data_depth_annotated"]) == 2
    assert "none of the dataset's 2 frames has a dense map there" in capsys.readouterr().err
    assert not (kitti_tree / "kitti_rgbd" / "dense").exists()
