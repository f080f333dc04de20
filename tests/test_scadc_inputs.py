"""SCADC's two inputs have one name each (``stereo``, ``lidar``) and one default each
(:mod:`depthseg.completion.inputs`) in every config, source and pipeline; a checkpoint written under the old stage-3
names (``joint.stereo_source``, ``joint.lidar_source``) still loads."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch

from depthseg.cli import main
from depthseg.completion.data import ScadcDataConfig
from depthseg.completion.inputs import DEFAULT_LIDAR, DEFAULT_STEREO
from depthseg.engine.config import ConfigError, config_to_dict, load_config
from depthseg.pipeline.kitti import KittiStages
from depthseg.segmentation.architectures import architecture
from depthseg.segmentation.checkpoint import read_checkpoint
from depthseg.segmentation.config import DataConfig, JointConfig, ModelConfig, SegConfig
from tests.seg_fixtures import make_tiny_layout

from .conftest import REPO


def _fields(cls) -> dict[str, object]:
    return {f.name: f.default for f in dataclasses.fields(cls)}


def test_each_input_has_one_name_and_one_default_everywhere():
    assert (DEFAULT_STEREO, DEFAULT_LIDAR) == ("sgbm", "ipbasic")
    for cls in (ScadcDataConfig, JointConfig, KittiStages):  # train-depth data., train-seg joint., run stages.
        fields = _fields(cls)
        assert (fields["stereo"], fields["lidar"]) == (DEFAULT_STEREO, DEFAULT_LIDAR), cls.__name__
        assert not {"stereo_source", "lidar_source"} & set(fields), cls.__name__


def test_stage3_reads_its_inputs_from_joint_stereo_and_lidar():
    config = REPO / "configs" / "scadc_ssma_synth.yaml"
    cfg = load_config(SegConfig, config, ["joint.stereo=psmnet", "joint.lidar=ssdc"])
    raw = architecture(cfg).dataset_options(cfg)["raw_maps"]
    assert (raw["stereo"], raw["lidar"]) == ("depth/psmnet", "depth/ssdc")
    with pytest.raises(ConfigError, match="joint.stereo_source"):
        load_config(SegConfig, config, ["joint.stereo_source=psmnet"])


def test_a_checkpoint_written_under_the_old_joint_names_still_evaluates(tmp_path):
    data = make_tiny_layout(tmp_path / "data", n_train=1, n_val=1)
    cfg = SegConfig(model=ModelConfig(backbone="resnet18", width=0.125, weights_backbone="none"),
                    data=DataConfig(root=str(data), depth_source=""))
    config = config_to_dict(cfg)
    joint = config["joint"]
    joint["stereo_source"], joint["lidar_source"] = joint.pop("stereo"), joint.pop("lidar")  # as written before
    ckpt = tmp_path / "old.pt"
    torch.save({"model": architecture(cfg).build(cfg).state_dict(), "config": config, "step": 3}, ckpt)
    _, loaded = read_checkpoint(ckpt)
    assert (loaded.joint.stereo, loaded.joint.lidar) == (DEFAULT_STEREO, DEFAULT_LIDAR)
    assert main(["evaluate-seg", "--checkpoint", str(ckpt), "--data", str(data), "--out", str(tmp_path / "e")]) == 0
    assert json.loads((tmp_path / "e" / "metrics.json").read_text())["model"]["step"] == 3
