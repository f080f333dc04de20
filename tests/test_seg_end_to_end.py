"""Instant end to end on a tiny layout: train-seg (RGB and RGB-D, a few steps) -> evaluate-seg -> compare."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from depthseg.cli import main
from depthseg.engine.config import TrainConfig, config_to_yaml
from depthseg.io.depth_png import write_depth_png
from depthseg.segmentation.config import DataConfig, ModelConfig, SegConfig
from depthseg.segmentation.transforms import AugmentConfig
from tests.seg_fixtures import TINY_H, TINY_W, make_tiny_layout


def _config(tmp_path, data, name: str, arch: str) -> str:
    cfg = SegConfig(
        train=dataclasses.replace(TrainConfig(), steps=1, batch_size=2, lr=1e-3, optimizer="adam", device="cpu",
                                  output_dir=str(tmp_path / "runs" / name), progress=False, workers=0),
        model=ModelConfig(arch=arch, backbone="resnet18", width=0.125, weights_backbone="none"),
        data=DataConfig(root=str(data), depth_source="sgbm"),
        depth=dataclasses.replace(SegConfig().depth, name="depth", fill="none"),
        augment=AugmentConfig(crop=(32, 64), val_size=(0, 0), photometric=False))
    path = tmp_path / f"{name}.yaml"
    path.write_text(config_to_yaml(cfg))
    return str(path)


@pytest.mark.slow
def test_train_evaluate_compare(tmp_path):
    data = make_tiny_layout(tmp_path / "data", n_train=2, n_val=2)
    rng = np.random.default_rng(0)
    for fid in (p.stem for p in (data / "image_2").iterdir()):  # a lidar whose top line is near row 20
        sparse = np.zeros((TINY_H, TINY_W), np.float32)
        sparse[20 + rng.integers(-2, 3, TINY_W), np.arange(TINY_W)] = 10.0
        write_depth_png(data / "velodyne_raw" / f"{fid}.png", sparse)
    evals = []
    for name, arch in (("adapnet_rgb", "adapnet_pp"), ("ssma_sgbm", "ssma")):
        assert main(["train-seg", "--config", _config(tmp_path, data, name, arch)]) == 0
        ckpt = tmp_path / "runs" / name / "checkpoints" / "last.pt"
        out = tmp_path / "eval" / name
        assert main(["evaluate-seg", "--checkpoint", str(ckpt), "--data", str(data), "--out", str(out),
                     "--save-predictions"]) == 0
        evals.append(f"{name}={out}")
    m = json.loads((tmp_path / "eval" / "ssma_sgbm" / "metrics.json").read_text())
    assert m["depth"] == "sgbm" and m["model"]["step"] == 1 and m["regions"]["upper"]["pixels"] > 0
    report = tmp_path / "report"
    assert main(["compare", *(a for e in evals for a in ("--eval", e)), "--out", str(report)]) == 0
    r = json.loads((report / "report.json").read_text())
    assert r["models"]["ssma_sgbm"]["scores"]["miou"]["mean"] == m["miou"]
    assert "qualitative" in r["figures"] and (report / "examples.png").is_file()
