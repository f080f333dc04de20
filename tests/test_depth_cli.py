"""End to end: ``depthseg depth`` and ``depthseg evaluate-depth`` on a tiny dataset built in tmp_path."""

import json

import cv2
import numpy as np
import pytest

import depthseg
from depthseg.cli import main
from depthseg.data.layout import DatasetLayout
from depthseg.depth.generate import dataset_frames, write_depth_maps
from depthseg.depth.source import DepthSource
from depthseg.errors import DepthsegError
from depthseg.geometry.disparity import disparity_to_depth
from depthseg.io.atomic import atomic_write_json
from depthseg.io.depth_png import read_depth_png, write_depth_png

W, H, F, B = 160, 48, 90.0, 0.54


def _textured_pair(rng, disp):
    """A random-textured left image and the right image seen with the given integer disparity per row band."""
    base = cv2.resize(rng.integers(0, 256, (H // 2, (W + 40) // 2), dtype=np.uint8), (W + 40, H),
                      interpolation=cv2.INTER_NEAREST)
    left = np.zeros((H, W), np.uint8)
    right = np.zeros((H, W), np.uint8)
    for y in range(H):
        left[y] = base[y, 20:20 + W]
        right[y] = base[y, 20 + disp[y]:20 + disp[y] + W]  # right pixel x sees left pixel x + d
    return np.repeat(left[..., None], 3, 2), np.repeat(right[..., None], 3, 2)


def _dataset(tmp_path, val=("b",)):
    rng = np.random.default_rng(0)
    root = tmp_path / "data"
    layout = DatasetLayout(root)
    disp_rows = np.where(np.arange(H) < H // 2, 6, 12)  # far upper half, near lower half, in pixels
    gt_disp = np.repeat(disp_rows[:, None], W, 1).astype(np.float32)
    gt = disparity_to_depth(gt_disp, F, B)
    for fid in ("a", "b"):
        left, right = _textured_pair(rng, disp_rows)
        layout.image_2(fid).parent.mkdir(parents=True, exist_ok=True)
        layout.image_3(fid).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(layout.image_2(fid)), left)
        cv2.imwrite(str(layout.image_3(fid)), right)
        lidar = np.zeros_like(gt)
        lidar[H // 2::3, ::2] = gt[H // 2::3, ::2]  # lidar covers the lower half
        write_depth_png(layout.velodyne_raw(fid), lidar)
        semi = np.where(np.arange(H)[:, None] >= H // 2, gt, 0)
        write_depth_png(layout.groundtruth(fid), semi)
        dense = gt.copy()
        dense[:4] = 0  # sky
        write_depth_png(root / "dense" / f"{fid}.png", dense)
        K = [[F, 0, W / 2], [0, F, H / 2], [0, 0, 1]]
        atomic_write_json(layout.calib(fid), {"K": K, "baseline": B, "image_size": [W, H]})
    (root / "splits").mkdir()
    layout.split_file("train").write_text("a\n")
    layout.split_file("val").write_text("".join(f"{v}\n" for v in val))
    return layout, gt


def test_depth_and_evaluate_end_to_end(tmp_path, capsys):
    layout, gt = _dataset(tmp_path)
    spec = "sgbm:num_disparities=32,fill=background"
    assert main(["depth", "--data", str(layout.root), "--source", spec]) == 0
    name = "sgbm-num_disparities-32-fill-background"
    for fid in ("a", "b"):
        d = read_depth_png(layout.depth(name, fid))
        assert d.shape == (H, W)
        inner = d[4:-4, 40:-4]  # away from borders
        assert np.mean(np.abs(inner - gt[4:-4, 40:-4]) / gt[4:-4, 40:-4] < 0.1) > 0.8
    assert "2 written, 0 kept" in capsys.readouterr().out

    # skip existing maps unless --overwrite
    path = layout.depth(name, "a")
    write_depth_png(path, np.ones((H, W), np.float32))
    assert main(["depth", "--data", str(layout.root), "--source", spec]) == 0
    assert "0 written, 2 kept" in capsys.readouterr().out
    assert read_depth_png(path).max() == 1.0
    assert main(["depth", "--data", str(layout.root), "--source", spec, "--overwrite", "--workers", "2"]) == 0
    assert "2 written" in capsys.readouterr().out and read_depth_png(path).max() > 1.0

    # an external copy of the ground truth must score perfectly
    assert main(["depth", "--data", str(layout.root), "--source",
                 f"external:{layout.root / 'groundtruth'}", "--name", "oracle"]) == 0
    out = tmp_path / "eval"
    args = ["evaluate-depth", "--data", str(layout.root), "--source", name, "--source", "oracle",
            "--split", "all", "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "[kitti]" in text and "[over_estimated]" in text and "[scadc]" in text and "oracle" in text
    assert "nearer neighbour's depth" in text and "smaller disparity" in text  # which devkit rule
    result = json.loads((out / "metrics.json").read_text())
    oracle = result["sources"]["oracle"]["mean"]
    assert oracle["kitti"]["all"]["rmse_mm"] == 0.0 and oracle["kitti"]["all"]["d1_pooled"] == 0.0
    assert oracle["kitti"]["upper"]["n_valid_px"] == 0  # the lidar ground truth stops at the top lidar row
    sg = result["sources"][name]["mean"]["kitti"]["lower"]
    assert 0 < sg["rmse_mm"] < 2000 and sg["completeness"] == 1.0
    assert sg["n_frames"] == 2 and sg["n_valid_px"] == 2 * (H // 2) * W  # counts in every row
    assert set(result["sources"][name]["per_frame"]) == {"a", "b"}
    assert sorted(p.name for p in (out / "figures").iterdir()) == ["a.png", "b.png"]
    assert cv2.imread(str(out / "figures" / "a.png")).shape[0] > 100

    assert main(args) == 2  # results exist
    assert "results exist (use --overwrite" in capsys.readouterr().err
    assert main(args + ["--overwrite", "--figures", "1"]) == 0
    capsys.readouterr()

    # the same output name for other settings is refused, not mixed
    assert main(["depth", "--data", str(layout.root), "--source", f"external:{layout.root / 'dense'}",
                 "--name", "oracle"]) == 2
    assert "oracle/source.json: maps there were made with other settings" in capsys.readouterr().err

    # dense ground truth: the upper scene is scored; the oracle (lidar-only gt) covers none of it
    assert main(["evaluate-depth", "--data", str(layout.root), "--source", spec, "--source", "oracle",
                 "--gt", "dense", "--figures", "0"]) == 0  # a spec names the folder it wrote
    capsys.readouterr()
    dense = json.loads((layout.root / "eval/depth/val-dense/metrics.json").read_text())
    up_oracle = dense["sources"]["oracle"]["mean"]["scadc"]["upper"]
    assert up_oracle["completeness"] == 0.0 and up_oracle["n_frames"] == 1
    assert up_oracle["rmse_m"] > 1.0  # scored on the devkit's fill (the top lidar row extended upwards)
    up_sgbm = dense["sources"][name]["mean"]["scadc"]["upper"]
    assert up_sgbm["completeness"] == 1.0 and up_sgbm["completeness_delta1"] > 0.5
    # over estimated pixels only, the oracle has nothing up there: the frame is left out for both sources
    est = {s: dense["sources"][s]["mean"]["over_estimated"]["upper"] for s in ("oracle", name)}
    assert est["oracle"]["n_frames"] == est[name]["n_frames"] == 0 and est[name]["rmse_mm"] is None


def test_errors_are_one_line(tmp_path, capsys):
    layout, _ = _dataset(tmp_path, val=())
    assert main(["depth", "--data", str(layout.root), "--source", "nope"]) == 2
    assert capsys.readouterr().err.strip() == (
        "depthseg depth: error: unknown depth source 'nope'; valid: external, ipbasic, pick, psmnet, scadc, sgbm, "
        "shuffle, ssdc (their options: depthseg depth --help)")
    assert main(["depth", "--data", str(layout.root), "--source", "sgbm:num_disparities=32", "--split", "val"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "val.txt: split 'val' is empty" in err
    (tmp_path / "ext").mkdir()
    assert main(["depth", "--data", str(layout.root), "--source", f"external:{tmp_path / 'ext'}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "ext/a.png: external depth map of frame a not found" in err
    assert main(["depth", "--data", str(layout.root), "--source", "sgbm:num_disparities=32"]) == 0
    capsys.readouterr()
    assert main(["evaluate-depth", "--data", str(layout.root), "--source", "sgbm-num_disparities-32"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "val.txt: split 'val' is empty" in err
    assert main(["evaluate-depth", "--data", str(layout.root), "--source", "psm", "--split", "train"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no maps of source 'psm' (have: sgbm-num_disparities-32" in err


def test_evaluate_names_a_missing_lidar_map(tmp_path, capsys):
    layout, _ = _dataset(tmp_path)
    main(["depth", "--data", str(layout.root), "--source", "sgbm:num_disparities=32"])
    (layout.root / "velodyne_raw" / "b.png").unlink()
    capsys.readouterr()
    assert main(["evaluate-depth", "--data", str(layout.root), "--source", "sgbm-num_disparities-32"]) == 2
    assert "velodyne_raw/b.png" in capsys.readouterr().err


def test_evaluate_skips_frames_without_ground_truth_and_fails_when_none_has_it(tmp_path, capsys):
    layout, _ = _dataset(tmp_path)
    main(["depth", "--data", str(layout.root), "--source", "sgbm:num_disparities=32"])
    (layout.root / "groundtruth" / "b.png").unlink()
    capsys.readouterr()
    assert main(["evaluate-depth", "--data", str(layout.root), "--source", "sgbm-num_disparities-32",
                 "--split", "all"]) == 0
    out = capsys.readouterr().out
    assert "1 frames" in out and "skipped 1 frame(s) without KITTI (lidar) ground truth: b" in out
    metrics = json.loads((layout.root / "eval" / "depth" / "all-groundtruth" / "metrics.json").read_text())
    assert metrics["frames"] == ["a"] and metrics["without_gt"] == ["b"]
    assert main(["evaluate-depth", "--data", str(layout.root), "--source", "sgbm-num_disparities-32"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "groundtruth: none of the 1 frames has KITTI (lidar) ground truth" in err


class _MeanOfInputs(DepthSource):
    """A stand-in for scadc: fuses two other sources' maps read from OUT/depth/<name>/."""

    kind = "mean-test"

    def __init__(self, a: str, b: str) -> None:
        self.requires = (a, b)

    @classmethod
    def from_spec(cls, spec):
        raise NotImplementedError

    @property
    def name(self) -> str:
        return "mean"

    def compute(self, frame):
        a, b = (frame.inputs[n] for n in self.requires)
        return np.where((a > 0) & (b > 0), (a + b) / 2, 0)


def test_a_source_fusing_other_sources_plugs_in(tmp_path):
    layout, _ = _dataset(tmp_path)
    fusion = _MeanOfInputs("sgbm-num_disparities-32", "oracle")
    with pytest.raises(DepthsegError, match=r"depth/sgbm-num_disparities-32/a\.png: input depth map of source "
                                            r"'sgbm-num_disparities-32' needed by 'mean' not found"):
        write_depth_maps(layout, fusion, ["a", "b"], progress=False)
    assert main(["depth", "--data", str(layout.root), "--source", "sgbm:num_disparities=32"]) == 0
    assert main(["depth", "--data", str(layout.root), "--source", f"external:{layout.root / 'groundtruth'}",
                 "--name", "oracle"]) == 0
    summary = write_depth_maps(layout, fusion, ["a", "b"], progress=False)
    assert summary.written == 2
    a = read_depth_png(layout.depth("sgbm-num_disparities-32", "b"))
    b = read_depth_png(layout.depth("oracle", "b"))
    want = np.where((a > 0) & (b > 0), (a + b) / 2, 0)
    np.testing.assert_allclose(read_depth_png(layout.depth("mean", "b")), want, atol=1 / 256)
    assert (want > 0).any()


def _depth(layout, *args):
    return main(["depth", "--data", str(layout.root), *args])


def _record(layout, name):
    return json.loads((layout.root / "depth" / name / "source.json").read_text())


def test_overwrite_with_other_settings_replaces_the_whole_folder(tmp_path, capsys):
    layout, _ = _dataset(tmp_path)
    lidar, dense = f"external:{layout.root / 'velodyne_raw'}", f"external:{layout.root / 'dense'}"
    assert _depth(layout, "--source", lidar, "--name", "x") == 0
    assert _record(layout, "x")["directory"] == str(layout.root / "velodyne_raw")
    assert _depth(layout, "--source", dense, "--name", "x", "--split", "val") == 2  # no --overwrite: refused
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "x/source.json: maps there were made with other settings" in err
    assert _depth(layout, "--source", dense, "--name", "x", "--overwrite", "--split", "val") == 0
    assert "1 written, 0 kept" in capsys.readouterr().out
    record = _record(layout, "x")
    assert record["directory"] == str(layout.root / "dense")
    assert record["depthseg_version"] == depthseg.__version__
    # the train frame's velodyne_raw map is gone, not left beside the dense map of the val frame
    assert sorted(p.name for p in (layout.root / "depth" / "x").glob("*.png")) == ["b.png"]
    np.testing.assert_array_equal(read_depth_png(layout.depth("x", "b")), read_depth_png(layout.dense("b")))


def test_an_interrupted_run_leaves_its_record_and_a_folder_without_one_is_refused(tmp_path, capsys):
    layout, _ = _dataset(tmp_path)
    partial = tmp_path / "partial"
    partial.mkdir()
    (partial / "a.png").write_bytes(layout.velodyne_raw("a").read_bytes())  # frame b is missing: the run stops
    assert _depth(layout, "--source", f"external:{partial}", "--name", "x") == 2
    assert "partial/b.png: external depth map of frame b not found" in capsys.readouterr().err
    assert layout.depth("x", "a").is_file()  # written before the failure, and its settings are on record
    assert _record(layout, "x")["directory"] == str(partial)
    assert _depth(layout, "--source", f"external:{layout.root / 'dense'}", "--name", "x") == 2
    assert "x/source.json: maps there were made with other settings" in capsys.readouterr().err

    # a folder holding maps but no record (an older tool, files copied in): settings unknown, refused
    (layout.root / "depth" / "x" / "source.json").unlink()
    assert _depth(layout, "--source", f"external:{layout.root / 'dense'}", "--name", "x") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"{layout.root / 'depth' / 'x'}: holds 1 depth map(s) but no source.json" in err and "--overwrite" in err
    assert not (layout.root / "depth" / "x" / "source.json").exists()
    assert _depth(layout, "--source", f"external:{layout.root / 'dense'}", "--name", "x", "--overwrite") == 0
    assert "2 written, 0 kept" in capsys.readouterr().out
    assert _record(layout, "x")["directory"] == str(layout.root / "dense")
    for fid in ("a", "b"):
        np.testing.assert_array_equal(read_depth_png(layout.depth("x", fid)), read_depth_png(layout.dense(fid)))


def test_same_settings_keep_existing_maps_and_the_record(tmp_path, capsys):
    layout, _ = _dataset(tmp_path)
    src = f"external:{layout.root / 'dense'}"
    assert _depth(layout, "--source", src, "--name", "x", "--split", "train") == 0
    assert "1 written, 0 kept" in capsys.readouterr().out
    record_path = layout.root / "depth" / "x" / "source.json"
    # a record from before the version was stored: the same settings, so still accepted and kept as is
    old = {k: v for k, v in _record(layout, "x").items() if k != "depthseg_version"}
    atomic_write_json(record_path, old)
    marker = np.full((H, W), 7.0, np.float32)
    write_depth_png(layout.depth("x", "a"), marker)
    assert _depth(layout, "--source", src, "--name", "x") == 0
    assert "1 written, 1 kept" in capsys.readouterr().out
    assert read_depth_png(layout.depth("x", "a")).max() == 7.0  # kept, not recomputed
    assert layout.depth("x", "b").is_file()
    assert json.loads(record_path.read_text()) == old


def test_a_failed_first_frame_leaves_no_folder(tmp_path, capsys):
    layout, _ = _dataset(tmp_path)
    (tmp_path / "ext").mkdir()
    assert _depth(layout, "--source", f"external:{tmp_path / 'ext'}", "--name", "x") == 2
    capsys.readouterr()
    assert not (layout.root / "depth" / "x").exists()


@pytest.mark.parametrize("name", ["../../escaped", "a/b", ".", "..", "", "x&kind=disparity", "x,kind=disparity",
                                  "sp ace"])
def test_name_must_be_a_plain_folder_name(tmp_path, capsys, name):
    layout, _ = _dataset(tmp_path)
    assert _depth(layout, "--source", f"external:{layout.root / 'dense'}", "--name", name) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--name {name!r}: use only letters, digits" in err
    assert not (layout.root / "depth").exists()
    assert not (tmp_path / "escaped").exists() and not (tmp_path.parent / "escaped").exists()


def test_name_option_of_the_spec_is_checked_too(tmp_path, capsys):
    layout, _ = _dataset(tmp_path)
    assert _depth(layout, "--source", f"external:{layout.root / 'dense'},name=../escaped") == 2
    assert "external: name '../escaped': use only letters" in capsys.readouterr().err
    assert not (layout.root / "escaped").exists()
    assert _depth(layout, "--source", f"external:{layout.root / 'dense'}", "--name", "ok.v2_x-1") == 0
    assert layout.depth("ok.v2_x-1", "a").is_file()


def test_dataset_frames_of_all_skips_missing_and_empty_splits(tmp_path):
    layout, _ = _dataset(tmp_path, val=())
    assert dataset_frames(layout, "all") == ["a"]  # val is empty
    layout.split_file("val").write_text("b\na\n")
    assert dataset_frames(layout, "all") == ["a", "b"]
    layout.split_file("train").unlink()
    assert dataset_frames(layout, "all") == ["b", "a"]
    with pytest.raises(DepthsegError, match=r"train\.txt: split file not found"):
        dataset_frames(layout, "train")
    layout.split_file("val").write_text("\n")
    with pytest.raises(DepthsegError, match=r"splits: no frame in any split \(is .* a match-raw output\?\)"):
        dataset_frames(layout, "all")


def test_the_kitti_table_scores_every_gt_pixel_after_the_depth_devkit_fill(tmp_path, capsys):
    layout, gt = _dataset(tmp_path)
    holey = tmp_path / "holey"
    for fid in ("a", "b"):
        m = read_depth_png(layout.groundtruth(fid))
        m[:, 1::2] = 0  # every other column missing: filled by a neighbour of the same row, the same depth
        m[H - 1, :] = 0
        m[H - 1, W // 2] = 1.0  # last row: one wrong estimate, which the fill spreads over the row
        write_depth_png(holey / f"{fid}.png", m)
    assert _depth(layout, "--source", f"external:{holey}", "--name", "holey") == 0
    assert main(["evaluate-depth", "--data", str(layout.root), "--source", "holey", "--figures", "1"]) == 0
    text = capsys.readouterr().out
    assert "[over_estimated] over estimated pixels only" in text and "read it with completeness" in text
    result = json.loads((layout.root / "eval/depth/val-groundtruth/metrics.json").read_text())
    kitti = result["sources"]["holey"]["mean"]["kitti"]["lower"]
    est = result["sources"]["holey"]["mean"]["over_estimated"]["lower"]
    n_gt = (H // 2) * W
    assert est["completeness"] == pytest.approx(((H // 2 - 1) * W // 2 + 1) / n_gt)
    assert est["n_scored_px"] == (H // 2 - 1) * W // 2 + 1 and est["n_valid_px"] == n_gt
    assert kitti["n_scored_px"] == n_gt and kitti["n_valid_px"] == n_gt  # the default scores every gt pixel
    # the wrong row (depth 1 m against ~8 m) weighs one pixel without filling, a whole row with it
    assert kitti["d1_pooled"] == pytest.approx(W / n_gt, rel=1e-6)
    assert kitti["rmse_mm"] > est["rmse_mm"] > 0
    assert (layout.root / "eval/depth/val-groundtruth/figures/b.png").is_file()


def test_every_source_is_averaged_over_the_same_frames(tmp_path, capsys):
    """A source without estimates on a hard frame must not average its easy frames only."""
    layout, _ = _dataset(tmp_path)
    easy_only, good = tmp_path / "easy_only", tmp_path / "good"
    for fid in ("a", "b"):
        m = read_depth_png(layout.groundtruth(fid))
        write_depth_png(good / f"{fid}.png", m * 1.01)
        write_depth_png(easy_only / f"{fid}.png", m if fid == "a" else np.zeros_like(m))  # abstains on b
    assert _depth(layout, "--source", f"external:{easy_only}", "--name", "easy_only") == 0
    assert _depth(layout, "--source", f"external:{good}", "--name", "good") == 0
    assert main(["evaluate-depth", "--data", str(layout.root), "--source", "easy_only", "--source", "good",
                 "--split", "all", "--figures", "0"]) == 0
    text = capsys.readouterr().out
    assert "lower: 1 frame(s) left out" in text
    result = json.loads((layout.root / "eval/depth/all-groundtruth/metrics.json").read_text())
    est = {s: result["sources"][s]["mean"]["over_estimated"]["lower"] for s in ("easy_only", "good")}
    assert est["easy_only"]["n_frames"] == est["good"]["n_frames"] == 1  # frame b: easy_only has no estimate
    assert result["frame_sets"]["over_estimated"]["lower"] == {"n_frames": 1, "left_out": ["b"]}
    kitti = {s: result["sources"][s]["mean"]["kitti"]["lower"] for s in ("easy_only", "good")}
    assert kitti["easy_only"]["n_frames"] == kitti["good"]["n_frames"] == 2
    assert kitti["easy_only"]["rmse_mm"] > kitti["good"]["rmse_mm"]  # its empty frame counts against it
    assert kitti["easy_only"]["n_unfilled_px"] == (H // 2) * W  # scored with the devkit's -1 m marker


def _big_dataset(tmp_path, w=1242, h=375):
    """Two frames of KITTI size with external maps only: 'inside' is exact in the 1216x352 crop, wrong outside."""
    layout = DatasetLayout(tmp_path / "big")
    gt = np.full((h, w), 20.0, np.float32)
    inside = np.full((h, w), 5.0, np.float32)
    top, left = h - 352, (w - 1216) // 2
    inside[top:, left:left + 1216] = 20.0
    lidar = np.zeros((h, w), np.float32)
    lidar[h // 2::4, ::3] = 20.0
    maps = tmp_path / "inside"
    for fid in ("a", "b"):
        layout.image_2(fid).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(layout.image_2(fid)), np.zeros((h, w, 3), np.uint8))
        write_depth_png(layout.velodyne_raw(fid), lidar)
        write_depth_png(layout.groundtruth(fid), gt)
        write_depth_png(maps / f"{fid}.png", inside)
        atomic_write_json(layout.calib(fid), {"K": [[700.0, 0, w / 2], [0, 700.0, h / 2], [0, 0, 1]],
                                              "baseline": 0.54, "image_size": [w, h]})
    (layout.root / "splits").mkdir()
    layout.split_file("train").write_text("a\n")
    layout.split_file("val").write_text("b\n")
    return layout


def test_crop_kitti_scores_the_bottom_centre_1216x352(tmp_path, capsys):
    layout = _big_dataset(tmp_path)
    assert _depth(layout, "--source", f"external:{tmp_path / 'inside'}", "--name", "inside") == 0
    base = ["evaluate-depth", "--data", str(layout.root), "--source", "inside", "--figures", "1"]
    assert main(base + ["--crop", "kitti"]) == 0
    assert "(KITTI 1216x352 bottom-centre crop)" in capsys.readouterr().out
    crop = json.loads((layout.root / "eval/depth/val-groundtruth-crop_kitti/metrics.json").read_text())
    m = crop["sources"]["inside"]["mean"]["kitti"]["all"]
    assert crop["crop"] == "kitti" and m["rmse_mm"] == 0.0 and m["n_valid_px"] == 352 * 1216
    assert (layout.root / "eval/depth/val-groundtruth-crop_kitti/figures/b.png").is_file()
    assert main(base) == 0
    capsys.readouterr()
    full = json.loads((layout.root / "eval/depth/val-groundtruth/metrics.json").read_text())
    assert full["sources"]["inside"]["mean"]["kitti"]["all"]["rmse_mm"] > 1000


def test_crop_kitti_refuses_small_frames(tmp_path, capsys):
    layout, _ = _dataset(tmp_path)
    assert _depth(layout, "--source", f"external:{layout.root / 'groundtruth'}", "--name", "oracle") == 0
    capsys.readouterr()
    assert main(["evaluate-depth", "--data", str(layout.root), "--source", "oracle", "--crop", "kitti"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "groundtruth/b.png: --crop kitti needs frames of at least 1216x352" in err


def test_a_lidar_only_source_does_not_read_the_right_image(tmp_path, capsys):
    layout, _ = _dataset(tmp_path)
    layout.image_3("a").write_bytes(b"not a png")
    assert main(["depth", "--data", str(layout.root), "--source", "ipbasic"]) == 0
    assert read_depth_png(layout.depth("ipbasic", "a")).max() > 0
    capsys.readouterr()
    assert main(["depth", "--data", str(layout.root), "--source", "sgbm:num_disparities=32"]) == 2
    assert "image_3/a.png: unreadable image" in capsys.readouterr().err


def test_the_command_line_choices_are_the_evaluators():
    from depthseg.cli import evaluate_depth as cli
    from depthseg.depth import evaluate

    assert cli.GT_KINDS == tuple(evaluate.GT_FOLDERS) and cli.CROPS == evaluate.CROPS
