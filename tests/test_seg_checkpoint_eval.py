"""evaluate-seg and predict on a train-seg checkpoint (an untrained tiny SSMA saved as the engine saves it)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import torch

from depthseg.cli import main
from depthseg.engine.config import config_to_dict
from depthseg.io.images import read_png_unchanged
from depthseg.segmentation.architectures import architecture
from depthseg.segmentation.config import DataConfig, ModelConfig, SegConfig
from depthseg.segmentation.transforms import AugmentConfig
from tests.seg_fixtures import TINY_H, TINY_W, make_tiny_layout


def test_evaluate_and_predict_from_a_checkpoint(tmp_path):
    data = make_tiny_layout(tmp_path / "data", n_train=1, n_val=2)
    torch.manual_seed(0)
    cfg = SegConfig(model=ModelConfig(arch="ssma", backbone="resnet18", width=0.125, weights_backbone="none"),
                    data=DataConfig(root=str(data), depth_source="sgbm"),
                    depth=dataclasses.replace(SegConfig().depth, name="depth", fill="none"),
                    augment=dataclasses.replace(AugmentConfig(), resize=0.5))
    ckpt = tmp_path / "best.pt"
    torch.save({"model": architecture(cfg).build(cfg).state_dict(), "config": config_to_dict(cfg), "step": 7}, ckpt)

    out = tmp_path / "eval"
    assert main(["evaluate-seg", "--checkpoint", str(ckpt), "--data", str(data), "--out", str(out),
                 "--save-predictions"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["depth"] == "sgbm" and m["encoding"] == "depth" and m["checkpoint"] == str(ckpt.resolve())
    assert m["model"]["step"] == 7 and m["model"]["modality"] == "rgbd" and m["model"]["resize"] == 0.5
    assert m["frames"] == ["000001_10", "000002_10"]
    assert (m["regions"] is not None) == (data / "velodyne_raw").is_dir()  # regions only with lidar
    pred = read_png_unchanged(out / "pred" / "000001_10.png")
    assert pred.shape == (TINY_H, TINY_W)  # scored at the label's size although the network saw half of it

    sub = tmp_path / "submission"
    assert main(["predict", "--checkpoint", str(ckpt), "--images", str(data / "image_2"), "--depth",
                 str(data / "depth" / "sgbm"), "--out", str(sub), "--kitti-submission"]) == 0
    ids = read_png_unchanged(sub / "000001_10.png")
    assert ids.shape == (TINY_H, TINY_W) and np.isin(ids, [7, 8, 11, 12, 13, 17, 19, 20, 21, 22, 23, 24, 25, 26,
                                                           27, 28, 31, 32, 33]).all()
    # the network is deterministic: the submission is the evaluation's prediction in label ids
    from depthseg.io.labels import train_ids_to_label_ids
    assert np.array_equal(ids, train_ids_to_label_ids(pred))
