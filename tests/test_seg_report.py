"""evaluate-seg on saved predictions, the comparison report from two evaluations, and a recomputation of mIoU
from the saved predictions."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from depthseg.cli import main
from depthseg.io.atomic import atomic_write_png
from depthseg.io.depth_png import write_depth_png
from depthseg.io.images import read_png_unchanged

H, W = 24, 32
IDS = ("000000_10", "000001_10", "000002_10")


def _frame_label(rng: np.random.Generator) -> np.ndarray:
    label = np.zeros((H, W), np.uint8)          # road
    label[: H // 3] = 10                        # sky
    label[H // 3: H // 2] = 2                   # building
    label[H // 2:, : W // 4] = 13               # car
    label[H // 3: H // 2, W // 2: W // 2 + 2] = 5   # pole, in the upper scene
    label[rng.random((H, W)) < 0.05] = 255      # a few unlabelled pixels
    return label


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> dict:
    """A dataset folder (image, semantic, velodyne_raw, one depth source, val split) and two prediction folders:
    "rgb" with noise everywhere, "rgbd" with less noise in the upper scene."""
    root = tmp_path_factory.mktemp("segeval")
    data = root / "data"
    rng = np.random.default_rng(0)
    for i, fid in enumerate(IDS):
        (data / "calib").mkdir(parents=True, exist_ok=True)
        (data / "calib" / f"{fid}.json").write_text(json.dumps(
            {"K": [[40.0, 0, W / 2], [0, 40.0, H / 2], [0, 0, 1]], "baseline": 0.54, "image_size": [W, H],
             "source": {"drive": f"drive_{i % 2}"}}))
        label = _frame_label(rng)
        atomic_write_png(data / "semantic" / f"{fid}.png", label)
        atomic_write_png(data / "image_2" / f"{fid}.png", rng.integers(0, 255, (H, W, 3), dtype=np.uint8))
        sparse = np.zeros((H, W), np.float32)
        sparse[H // 2 + rng.integers(-2, 3, W), np.arange(W)] = 20.0   # top lidar line near the middle
        sparse[H - 2] = 5.0
        write_depth_png(data / "velodyne_raw" / f"{fid}.png", sparse)
        write_depth_png(data / "depth" / "scadc" / f"{fid}.png", rng.uniform(2, 80, (H, W)).astype(np.float32))
        for name, noise_upper in (("rgb", 0.4), ("rgbd", 0.1)):
            pred = np.where(label == 255, 0, label).astype(np.uint8)
            noise = rng.random((H, W)) < np.where(np.arange(H)[:, None] < H // 2, noise_upper, 0.15)
            pred[noise] = rng.integers(0, 19, int(noise.sum()))
            atomic_write_png(root / f"pred_{name}" / f"{fid}.png", pred)
    (data / "splits").mkdir()
    (data / "splits" / "val.txt").write_text("\n".join(IDS) + "\n")
    return {"root": root, "data": data}


def _evaluate(dataset, name: str, *extra: str) -> Path:
    out = dataset["root"] / f"eval_{name}"
    if not (out / "metrics.json").is_file():
        assert main(["evaluate-seg", "--predictions", str(dataset["root"] / f"pred_{name}"), "--data",
                     str(dataset["data"]), "--out", str(out), "--save-predictions", *extra]) == 0
    return out


def _miou_from_pngs(pred_dir: Path, label_dir: Path, ids) -> float:
    """An independent mIoU (numpy bincount), as the acceptance check outside the repo computes it."""
    cm = np.zeros((19, 19), np.int64)
    for fid in ids:
        gt = read_png_unchanged(label_dir / f"{fid}.png").astype(np.int64).ravel()
        pr = read_png_unchanged(pred_dir / f"{fid}.png").astype(np.int64).ravel()
        keep = gt != 255
        cm += np.bincount(gt[keep] * 19 + pr[keep], minlength=361).reshape(19, 19)
    tp, union = np.diag(cm), cm.sum(0) + cm.sum(1) - np.diag(cm)
    return float(np.mean(tp[union > 0] / union[union > 0]))


def test_evaluate_seg_writes_metrics_and_predictions(dataset, capsys):
    out = _evaluate(dataset, "rgb")
    m = json.loads((out / "metrics.json").read_text())
    assert m["kind"] == "depthseg evaluate-seg" and m["frames"] == list(IDS) and m["split"] == "val"
    assert set(m["regions"]) == {"upper", "lower"}
    assert {"miou", "pixel_accuracy", "iou", "miou_populated", "confusion"} <= set(m["regions"]["upper"])
    assert 0 < m["miou"] < 1 and len(m["confusion"]) == 19 and m["predictions"] == "pred"
    assert len(m["iou"]) == 19 and m["data"] == str(dataset["data"].resolve())
    assert m["drives"] == ["drive_0", "drive_1"]
    for fid in IDS:
        assert read_png_unchanged(out / "pred" / f"{fid}.png").dtype == np.uint8
        assert read_png_unchanged(out / "pred_color" / f"{fid}.png").shape == (H, W, 3)
    # the check outside the repo: mIoU recomputed from saved predictions and labels equals metrics.json
    assert _miou_from_pngs(out / "pred", dataset["data"] / "semantic", m["frames"]) == pytest.approx(m["miou"])
    # refuses to overwrite, replaces with --overwrite
    argv = ["evaluate-seg", "--predictions", str(out), "--data", str(dataset["data"]), "--out", str(out)]
    assert main(argv) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main([*argv, "--overwrite"]) == 0
    assert json.loads((out / "metrics.json").read_text())["miou"] == pytest.approx(m["miou"])
    assert not (out / "pred").exists()  # this run saved no predictions
    assert main(["evaluate-seg", "--predictions", str(dataset["root"] / "pred_rgb"), "--data", str(dataset["data"]),
                 "--out", str(out), "--save-predictions", "--overwrite"]) == 0


def test_compare_report_numbers_come_from_the_evaluations(dataset, tmp_path):
    rgb = _evaluate(dataset, "rgb")
    rgbd = _evaluate(dataset, "rgbd", "--depth", "scadc")
    out = tmp_path / "report"
    assert main(["compare", "--eval", f"adapnet_rgb={rgb}", "--eval", f"ssma_scadc={rgbd}", "--out", str(out),
                 "--examples", "2"]) == 0
    m_rgb = json.loads((rgb / "metrics.json").read_text())
    m_rgbd = json.loads((rgbd / "metrics.json").read_text())
    report = json.loads((out / "report.json").read_text())
    assert report["baseline"] == "adapnet_rgb"
    ssma = report["models"]["ssma_scadc"]
    assert ssma["scores"]["miou"]["mean"] == m_rgbd["miou"]
    assert ssma["diff"]["upper_miou"] == pytest.approx(m_rgbd["regions"]["upper"]["miou"]
                                                       - m_rgb["regions"]["upper"]["miou"])
    assert ssma["diff"]["upper_miou"] > 0  # the better upper scene of the hand-made "rgbd" predictions shows
    md = (out / "report.md").read_text()
    summary = md.split("## Summary")[1].split("\n## ")[0]
    rows = {r.split("|")[1].strip(): [c.strip() for c in r.split("|")[2:-1]]
            for r in summary.splitlines() if r.startswith("| `")}
    for name, m in (("`adapnet_rgb`", m_rgb), ("`ssma_scadc`", m_rgbd)):
        cells = rows[name]
        assert cells[2] == f"{100 * m['miou']:.1f}"
        assert cells[4] == f"{100 * m['miou_fixed']:.1f}"
        assert cells[6] == f"{100 * m['pixel_accuracy']:.1f}"
        assert cells[8] == f"{100 * m['regions']['upper']['miou']:.1f}"
        assert cells[10] == f"{100 * m['regions']['upper']['miou_fixed']:.1f}"
        assert cells[12] == f"{100 * m['regions']['lower']['miou']:.1f}"
        assert cells[14] == f"{100 * m['regions']['lower']['miou_fixed']:.1f}"
    assert rows["`ssma_scadc`"][3] == f"{100 * (m_rgbd['miou'] - m_rgb['miou']):+.1f}"
    assert "## Where depth helps most" in md and "Scored drives (2)" in md
    for png in re.findall(r"\]\(([^)]+\.png)\)", md):
        assert (out / png).is_file(), png
    assert (out / "examples.png").is_file() and (out / "confusion_ssma_scadc.png").is_file()
    assert main(["compare", "--eval", f"a={rgb}", "--out", str(out)]) == 2  # no silent overwrite


def test_compare_seed_groups_report_mean_and_std(dataset, tmp_path):
    rgb = _evaluate(dataset, "rgb")
    rgbd = _evaluate(dataset, "rgbd", "--depth", "scadc")
    out = tmp_path / "report"
    assert main(["compare", "--eval", f"rgb@0={rgb}", "--eval", f"rgb@1={rgbd}", "--eval", f"ssma@0={rgbd}",
                 "--out", str(out), "--examples", "0"]) == 0
    report = json.loads((out / "report.json").read_text())
    a = json.loads((rgb / "metrics.json").read_text())["miou"]
    b = json.loads((rgbd / "metrics.json").read_text())["miou"]
    s = report["models"]["rgb"]["scores"]["miou"]
    assert s["n"] == 2 and s["mean"] == pytest.approx((a + b) / 2)
    assert s["std"] == pytest.approx(abs(a - b) / 2 ** 0.5)
    assert f"{100 * s['mean']:.1f} ± {100 * s['std']:.1f}" in (out / "report.md").read_text()
    # rgb@0, rgb@1 against ssma@0 cannot be paired by seed: the default comparison is left out with a note ...
    assert report["comparisons"] == [] and "cannot pair the runs of `ssma`" in report["warnings"][0]
    # ... and an explicit --pair is refused
    assert main(["compare", "--eval", f"rgb@0={rgb}", "--eval", f"rgb@1={rgbd}", "--eval", f"ssma@0={rgbd}",
                 "--out", str(tmp_path / "r3"), "--examples", "0", "--pair", "ssma:rgb"]) == 2
    assert main(["compare", "--eval", f"x={rgb}", "--eval", f"x={rgbd}", "--out", str(tmp_path / "r2")]) == 2


def test_report_lists_training_drives_and_flags_overlap(tmp_path):
    from depthseg.report.compare import build_report, render_markdown
    from depthseg.report.evaluations import Evaluation, group_evaluations
    from depthseg.segmentation.evaluate import EvalFrame, evaluate_predictions, evaluation_record

    label = np.zeros((4, 4), np.uint8)
    result = evaluate_predictions([EvalFrame("f", label, label)])
    evals = []
    for name, trained in (("rgb", ["d1", "d2"]), ("ssma", ["d2", "d3"])):
        record = evaluation_record(result, data=None, split="val", checkpoint=None, depth=None, encoding=None,
                                   predictions=False, drives=["d3"], model={"step": 40, "trained_drives": trained})
        evals.append(Evaluation(name, name, None, tmp_path / name, record))
    report = build_report(group_evaluations(evals))
    assert report["warnings"] == ["`ssma` trained on scored drives: d3 (its scores are not held-out scores)"]
    md = render_markdown(report)
    assert "`rgb` trained on 2 drives: `d1`, `d2`." in md and "Scored drives (1): `d3`." in md
    assert "held-out" in md.split("## Notes")[1]


def test_compare_paired_differences_and_fixed_class_list(dataset, tmp_path, capsys):
    from depthseg.report.bootstrap import verdict

    rgb = _evaluate(dataset, "rgb")
    rgbd = _evaluate(dataset, "rgbd", "--depth", "scadc")
    m_rgb = json.loads((rgb / "metrics.json").read_text())
    m_rgbd = json.loads((rgbd / "metrics.json").read_text())
    # metrics.json: the fixed list and the per-drive matrices (frames 0 and 2 are drive_0, frame 1 drive_1)
    assert m_rgb["classes"] == m_rgbd["classes"] == [0, 2, 5, 10, 13]
    assert m_rgb["class_list_names"] == ["road", "building", "pole", "sky", "car"]
    predicted = np.asarray(m_rgb["confusion"]).sum(axis=0) > 0
    assert m_rgb["stray"] == [n for i, n in enumerate(m_rgb["class_names"]) if predicted[i] and i not in
                              m_rgb["classes"]] and m_rgb["stray"]   # the noise predicts every class somewhere
    assert list(m_rgb["per_drive"]) == ["drive_0", "drive_1"]
    for key, total in (("all", m_rgb["confusion"]), ("upper", m_rgb["regions"]["upper"]["confusion"])):
        assert np.sum([np.asarray(g[key]) for g in m_rgb["per_drive"].values()], axis=0).tolist() == total
    assert m_rgb["regions"]["upper"]["classes"] != m_rgb["regions"]["lower"]["classes"]

    out = tmp_path / "report"
    assert main(["compare", "--eval", f"adapnet_rgb={rgb}", "--eval", f"ssma_scadc={rgbd}", "--out", str(out),
                 "--examples", "0", "--bootstrap", "300", "--bootstrap-seed", "3"]) == 0
    printed = capsys.readouterr().out
    report = json.loads((out / "report.json").read_text())
    assert report["classes"] == m_rgb["classes"] and report["class_list_names"] == m_rgb["class_list_names"]
    assert report["classes_upper"] == m_rgb["regions"]["upper"]["classes"]
    assert report["classes_lower"] == m_rgb["regions"]["lower"]["classes"]
    ssma = report["models"]["ssma_scadc"]
    assert ssma["scores"]["miou_fixed"]["mean"] == pytest.approx(m_rgbd["miou_fixed"])
    assert ssma["scores"]["upper_miou_fixed"]["mean"] == pytest.approx(m_rgbd["regions"]["upper"]["miou_fixed"])
    assert ssma["scores"]["lower_miou_fixed"]["values"] == [pytest.approx(m_rgbd["regions"]["lower"]["miou_fixed"])]
    assert ssma["excluded"] == m_rgbd["excluded_fixed"] and ssma["stray"] == m_rgbd["stray"]
    comps = report["comparisons"]
    assert [(c["a"], c["b"], c["metric"]) for c in comps] == [
        ("ssma_scadc", "adapnet_rgb", m) for m in ("miou", "miou_upper", "miou_lower")]
    assert comps[0]["diff"] == pytest.approx(m_rgbd["miou_fixed"] - m_rgb["miou_fixed"])
    assert comps[1]["diff"] == pytest.approx(m_rgbd["regions"]["upper"]["miou_fixed"]
                                             - m_rgb["regions"]["upper"]["miou_fixed"])
    assert all(c["n_drives"] == 2 and c["n_resamples"] == 300 and c["lo"] <= c["diff"] <= c["hi"] for c in comps)
    md = (out / "report.md").read_text()
    assert "## Paired differences" in md and "mIoU (fixed list)" in md.split("## Summary")[1]
    for c in comps:
        assert f"- {verdict(c)}" in md and verdict(c) in printed
    assert "Fixed class list (5 classes with ground-truth pixels in the scored frames): road, building, pole, sky, " \
           "car." in md
    if ssma["stray"]:
        assert f"`ssma_scadc` predicts classes absent from the ground truth (stray): {', '.join(ssma['stray'])}." in md

    # --pair picks the comparisons (A - B)
    out2 = tmp_path / "report2"
    assert main(["compare", "--eval", f"adapnet_rgb={rgb}", "--eval", f"ssma_scadc={rgbd}", "--out", str(out2),
                 "--examples", "0", "--pair", "adapnet_rgb:ssma_scadc", "--bootstrap", "50"]) == 0
    comps2 = json.loads((out2 / "report.json").read_text())["comparisons"]
    assert [c["a"] for c in comps2] == ["adapnet_rgb"] * 3
    assert comps2[0]["diff"] == pytest.approx(-comps[0]["diff"])
    assert main(["compare", "--eval", f"a={rgb}", "--eval", f"b={rgbd}", "--out", str(tmp_path / "r3"),
                 "--pair", "a:c"]) == 2
    assert "'c' is none of the models" in capsys.readouterr().err


def test_compare_reads_evaluations_written_before_the_fixed_list(dataset, tmp_path):
    rgb = _evaluate(dataset, "rgb")
    rgbd = _evaluate(dataset, "rgbd", "--depth", "scadc")
    m_rgbd = json.loads((rgbd / "metrics.json").read_text())
    old = tmp_path / "old_eval"
    old.mkdir()
    legacy = {k: v for k, v in m_rgbd.items()
              if k not in ("per_drive", "classes", "class_list_names", "miou_fixed", "excluded_fixed", "stray")}
    legacy["regions"] = {r: {k: v for k, v in s.items() if k not in ("classes", "class_list_names", "miou_fixed",
                                                                     "excluded_fixed", "stray")}
                         for r, s in m_rgbd["regions"].items()}
    (old / "metrics.json").write_text(json.dumps(legacy))
    out = tmp_path / "report"
    assert main(["compare", "--eval", f"rgb={rgb}", "--eval", f"old={old}", "--out", str(out), "--examples",
                 "0"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["comparisons"] == [] and report["classes"] == m_rgbd["classes"]
    assert report["models"]["old"]["scores"]["miou_fixed"]["mean"] == pytest.approx(m_rgbd["miou_fixed"])
    md = (out / "report.md").read_text()
    assert "paired differences left out: `old` record no per-drive confusion" in md.split("## Notes")[1]
    # evaluations with other ground-truth classes are refused, naming both folders
    other = tmp_path / "other_eval"
    other.mkdir()
    changed = dict(m_rgbd, classes=[0, 2, 10, 13])
    (other / "metrics.json").write_text(json.dumps(changed))
    from depthseg.errors import DepthsegError
    from depthseg.report.evaluations import group_evaluations, load_evaluation

    with pytest.raises(DepthsegError, match=r"other_eval/metrics.json: other ground-truth classes than .*eval_rgb"):
        group_evaluations([load_evaluation(f"rgb={rgb}"), load_evaluation(f"x={other}")])
