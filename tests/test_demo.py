"""The demo: the real command-line tools end to end (``depthseg demo --quick``) on a tiny synthetic world."""

from __future__ import annotations

import json

import numpy as np
import pytest

from depthseg.cli import main
from depthseg.data.layout import DatasetLayout
from depthseg.io.images import read_png_unchanged as read_label_png


def _confusion(layout, folder, ids, region=None):
    """The 19x19 confusion of the saved predictions of ``folder`` over ``ids`` (rows ground truth)."""
    from depthseg.segmentation.evaluate import upper_mask_of

    conf = np.zeros((19, 19), np.int64)
    for fid in ids:
        pred = read_label_png(folder / "pred" / f"{fid}.png")
        label = read_label_png(layout.semantic(fid))
        ok = label != 255
        if region is not None:
            upper = upper_mask_of(layout, fid)
            ok &= upper if region == "upper" else ~upper
        conf += np.bincount(label[ok].astype(np.int64) * 19 + pred[ok], minlength=19 * 19).reshape(19, 19)
    return conf


@pytest.mark.slow
def test_quick_demo_runs_every_stage_writes_its_report_and_a_rerun_skips_everything(quick_demo):
    out = quick_demo.out  # the suite's one quick demo (tests/quick_demo.py), from an installed copy where it can be
    printed = quick_demo.stdout
    n_stages = printed.count("running depthseg")
    assert f"[demo {n_stages}/{n_stages}] compare" in printed and "demo finished" in printed

    summary = json.loads((out / "summary.json").read_text())
    assert summary["split"] == "test" and summary["tuning_split"] == "val"
    assert set(summary["models"]) == {"adapnet_rgb", "adapnet_rgb_matched", "adapnet_scadc", "ssma_scadc",
                                      "ssma_shuffled", "ssma_rgb2"}
    assert set(summary["depth"]) == {"sgbm", "ipbasic", "scadc"}
    assert summary["depth"]["scadc"]["targets"] == "groundtruth" and summary["depth"]["scadc"]["split"] == "test"
    models = summary["models"]
    rgb, fused = models["adapnet_rgb"]["steps"], models["ssma_scadc"]["steps"]
    assert models["adapnet_rgb_matched"]["steps"] == rgb + models["ssma_scadc"]["trainings"]["ssma_scadc"]
    assert fused == sum(models["ssma_scadc"]["trainings"].values()) > rgb
    for model in models.values():
        assert 0.0 <= model["miou"] <= 1.0 and model["eval_dir"].startswith("eval/")
    pairs = {(c["a"], c["b"], c["metric"]) for c in summary["comparisons"]}
    for other in ("adapnet_rgb", "adapnet_rgb_matched", "ssma_shuffled", "ssma_rgb2"):
        for metric in ("miou", "miou_upper"):
            assert ("ssma_scadc", other, metric) in pairs
    for c in summary["comparisons"]:
        assert c["lo"] <= c["diff"] <= c["hi"]
    assert len(summary["verdicts"]) == len(summary["comparisons"])
    assert summary["seconds"]["train-scadc"] > 0
    # the learning curve: the half-budget point and the main run, by total steps, with its plateau verdict
    curve = summary["curves"]["ssma_scadc"]
    assert [p["steps"] for p in curve["points"]] == [18, 36]
    assert curve["points"][-1]["miou"] == models["ssma_scadc"]["miou"]
    assert curve["plateau"]["gain"] == pytest.approx(curve["points"][1]["miou"] - curve["points"][0]["miou"])
    assert len(summary["curve_verdicts"]) == 2 and (out / "learning_curve.png").stat().st_size > 1000
    report = (out / "report.md").read_text()
    assert f"| adapnet_rgb | none | {rgb} | {100 * models['adapnet_rgb']['miou']:.2f} |" in report
    assert all(v in report for v in summary["verdicts"])  # the verdicts are the generated sentences

    # cross-fitted SCADC depth: every training frame's map from the SCADC that never saw its drive
    from depthseg.depth.picked import read_picked

    layout = DatasetLayout(out / "rgbd")
    picked = read_picked(layout, "scadc-xfit")
    for k in range(2):
        for fid in layout.read_split(f"fold_{k}/val"):
            assert picked[fid] == f"scadc-fold{k}"
    assert all(picked[fid] == "scadc" for fid in layout.read_split("test"))
    assert models["ssma_scadc"]["depth"] == "scadc-xfit" and models["ssma_shuffled"]["depth"] == "shuffle-scadc-xfit"
    assert models["ssma_rgb2"]["depth"] is None

    # the scored drives are in no network's training data, nor in SCADC's
    test_drives = set(summary["drives"]["test"])
    assert test_drives and not test_drives & (set(summary["drives"]["train"]) | set(summary["drives"]["val"]))
    assert test_drives <= set(layout.read_val_drives())  # held out of any depth network's training
    for name in summary["models"]:
        metrics = json.loads((out / "eval" / name / "metrics.json").read_text())
        assert metrics["split"] == "test" and set(metrics["drives"]) == test_drives
        assert not set(metrics["drives"]) & set(metrics["model"]["trained_drives"])

    # each model's fixed-list mIoU recomputed from its saved predictions and the labels
    ids = layout.read_split("test")
    for key, region, classes in (("miou", None, "classes"), ("miou_upper", "upper", "classes_upper"),
                                 ("miou_lower", "lower", "classes_lower")):
        listed = summary[classes]
        for name, model in models.items():
            conf = _confusion(layout, out / model["eval_dir"], ids, region)
            assert sorted(np.flatnonzero(conf.sum(1)).tolist()) == listed
            tp = np.diag(conf)[listed]
            iou = tp / (conf.sum(0) + conf.sum(1) - np.diag(conf))[listed]
            assert model[key] == pytest.approx(iou.mean(), abs=1e-9), (name, key)

    # a rerun continues: every stage is done, nothing runs again
    again = quick_demo.again()
    assert again.returncode == 0, again.stderr[-2000:]
    assert again.stdout.count("done earlier") == n_stages and "running depthseg" not in again.stdout

    # --report-only writes the same summary again from the finished outputs, running nothing
    (out / "summary.json").unlink()
    again = quick_demo.again("--report-only")
    assert again.returncode == 0, again.stderr[-2000:]
    assert "running depthseg" not in again.stdout
    assert json.loads((out / "summary.json").read_text()) == summary
    record = out / "stages" / "compare.json"
    kept = record.read_bytes()
    record.unlink()
    try:
        again = quick_demo.again("--report-only")
        assert again.returncode == 2
        assert "--report-only needs a finished demo of these settings; not done: compare" in again.stderr
    finally:
        record.write_bytes(kept)


def test_demo_never_uses_or_replaces_a_folder_it_did_not_write(tmp_path, capsys):
    other = tmp_path / "mine"
    other.mkdir()
    (other / "thesis.tex").write_text("years of work")
    for extra in ([], ["--overwrite"]):
        assert main(["demo", "--quick", "--out", str(other), *extra]) == 2
        assert "not a demo folder (no demo.json); refusing to use or replace it" in capsys.readouterr().err
    assert (other / "thesis.tex").read_text() == "years of work"


def test_demo_stages_keep_validation_drives_out_of_training():
    from pathlib import Path

    from depthseg.pipeline.demo import PRESETS, demo_stages

    stages = demo_stages(Path("/x"), PRESETS["full"], seed=0, workers=2)
    names = [s.name for s in stages]
    assert {"train-ssma_scadc@0", "train-ssma_ipbasic@2", "train-ssma_sgbm@1"} <= set(names)
    from depthseg.completion.task import ScadcTrainConfig
    from depthseg.engine.config import load_config
    from depthseg.segmentation.config import SegConfig

    trainings = 0
    for s in stages:
        if s.argv[0] in ("train-seg", "train-depth"):
            trainings += 1
            overrides = [a for a in s.argv[3:] if "=" in a and "?" not in a]
            config = load_config(SegConfig if s.argv[0] == "train-seg" else ScadcTrainConfig, s.argv[2], overrides)
            assert str(config.train.output_dir) == f"/x/train/{s.name[len('train-'):]}"
            fold = s.name.startswith("train-scadc-fold")  # cross-fitting: the training drives outside a fold
            assert config.data.train_split == (f"fold_{s.name[-1]}/train" if fold else "train")
            assert config.data.val_split == "val"  # choices on val
        if s.argv[0] == "evaluate-seg":
            assert s.argv[s.argv.index("--split") + 1] == "test"  # scores on test
    # SCADC and its two cross-fitting folds; per seed: RGB, the matched control, an expert + SSMA for each source and
    # for the shuffled control, the second RGB expert and SSMA of ssma_rgb2; the learning curve's three other budgets
    assert trainings == 3 + 3 * (2 + 2 * 4 + 2) + 3 * 3
    assert "depth-scadc-xfit" in names and "train-ssma_rgb2@1" in names
