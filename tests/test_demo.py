"""The demo: the real command-line tools end to end (``depthseg demo --quick``) on a tiny synthetic world."""

from __future__ import annotations

import json

import numpy as np
import pytest

from depthseg.cli import main
from depthseg.data.layout import DatasetLayout
from depthseg.io.images import read_png_unchanged as read_label_png


@pytest.mark.slow
def test_quick_demo_runs_every_stage_writes_its_report_and_a_rerun_skips_everything(tmp_path, capsys):
    out = tmp_path / "demo"
    args = ["demo", "--quick", "--out", str(out), "--workers", "1"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "[demo 13/13] compare" in printed and "demo finished" in printed

    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["models"]) == {"adapnet_rgb", "ssma_scadc"}
    assert set(summary["depth"]) == {"sgbm", "ipbasic", "scadc"}
    for model in summary["models"].values():
        assert 0.0 <= model["miou"] <= 1.0 and model["eval_dir"].startswith("eval/")
    assert summary["seconds"]["train-scadc"] > 0
    report = (out / "report.md").read_text()
    rgb = summary["models"]["adapnet_rgb"]
    assert f"| adapnet_rgb | none | {100 * rgb['miou']:.2f} |" in report  # the report states the run's numbers

    # the scored drives are in no network's training data
    layout = DatasetLayout(out / "rgbd")
    assert not set(summary["drives"]["val"]) & set(summary["drives"]["train"])
    for name in summary["models"]:
        metrics = json.loads((out / "eval" / name / "metrics.json").read_text())
        assert not set(metrics["drives"]) & set(metrics["model"]["trained_drives"])

    # each model's mIoU recomputed from its saved predictions and the labels
    for name, model in summary["models"].items():
        conf = np.zeros((19, 19), np.int64)
        for fid in layout.read_split("val"):
            pred = read_label_png(out / "eval" / name / "pred" / f"{fid}.png")
            label = read_label_png(layout.semantic(fid))
            ok = label != 255
            conf += np.bincount(label[ok].astype(np.int64) * 19 + pred[ok], minlength=19 * 19).reshape(19, 19)
        tp, present = np.diag(conf), (conf.sum(0) + conf.sum(1)) > 0
        iou = tp[present] / (conf.sum(0) + conf.sum(1) - tp)[present]
        assert model["miou"] == pytest.approx(iou.mean(), abs=1e-6)

    # a rerun continues: every stage is done, nothing runs again
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert printed.count("done earlier") == 13 and "running depthseg" not in printed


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
            assert (config.data.train_split, config.data.val_split) == ("train", "val")
    assert trainings == 1 + 3 * (1 + 3 * 2)
