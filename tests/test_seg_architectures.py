"""The segmenter architectures (one object per ``model.arch``), and ``model.weights_backbone`` (was ``weights``):
the old key in a config file or an override is refused naming the new one, checkpoints written with it still
load."""

from __future__ import annotations

import typing
from pathlib import Path

import pytest
import torch

from depthseg.cli import main
from depthseg.engine.config import load_config
from depthseg.segmentation.architectures import ARCHITECTURES
from depthseg.segmentation.checkpoint import load_segmenter
from depthseg.segmentation.config import ModelConfig, SegConfig
from tests.seg_fixtures import make_tiny_layout
from tests.test_seg_tasks import _TINY, REPO

RGB = REPO / "configs" / "adapnet_rgb_synth.yaml"


def test_every_arch_has_its_architecture() -> None:
    arches = typing.get_args(typing.get_type_hints(ModelConfig)["arch"])
    assert len(arches) == 3 and set(ARCHITECTURES) == set(arches)
    assert all(a.name == name for name, a in ARCHITECTURES.items())


@pytest.mark.parametrize("config, extra, inputs", [
    ("adapnet_rgb_synth.yaml", [], ("rgb",)),
    ("adapnet_depth_synth.yaml", [], ("depth",)),
    ("ssma_synth.yaml", [], ("rgb", "depth")),
    ("ssma_synth.yaml", ["fusion.second_input=rgb", "data.depth_source="], ("rgb", "rgb")),
    ("scadc_ssma_synth.yaml", [], ("rgb", "stereo", "lidar", "sparse")),
])
def test_inputs_are_the_forward_arguments(config: str, extra: list[str], inputs: tuple[str, ...]) -> None:
    """What an architecture reads is what its network takes: the forward on a batch of those keys runs."""
    torch.set_num_threads(1)
    cfg = load_config(SegConfig, REPO / "configs" / config, ["model.width=0.125", *extra])
    arch = ARCHITECTURES[cfg.model.arch]
    assert arch.inputs(cfg) == inputs
    torch.manual_seed(0)
    model = arch.build(cfg, backbone_weights=False).eval()
    batch = {k: torch.rand(1, c, 32, 48) for k, c in zip(inputs, arch.input_channels(cfg))}
    with torch.no_grad():
        out = arch.forward(model, cfg, batch)
    assert out["out"].shape == (1, 19, 32, 48)


def test_the_old_weights_key_is_refused_naming_the_new_one(tmp_path: Path, capsys) -> None:
    old = tmp_path / "old.yaml"
    old.write_text(RGB.read_text().replace("  weights_backbone: none", "  weights: none"))
    assert "  weights: none" in old.read_text()
    assert main(["train-seg", "--config", str(old)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{old}: model.weights: renamed to model.weights_backbone" in err
    assert main(["train-seg", "--config", str(RGB), "model.weights=imagenet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "override model.weights: renamed to model.weights_backbone" in err


def test_a_checkpoint_written_with_the_old_key_still_loads(tmp_path: Path) -> None:
    torch.set_num_threads(1)
    data = make_tiny_layout(tmp_path / "data", n_train=2, n_val=1)
    assert main(["train-seg", "--config", str(RGB), *_TINY, "train.steps=1", "train.val_every=0",
                 "train.monitor=", f"data.root={data}", f"train.output_dir={tmp_path / 'run'}"]) == 0
    ckpt = torch.load(tmp_path / "run" / "checkpoints" / "last.pt", weights_only=True)
    model = ckpt["config"]["model"]
    ckpt["config"]["model"] = {("weights" if k == "weights_backbone" else k): v for k, v in model.items()}
    torch.save(ckpt, tmp_path / "old.pt")  # as train-seg wrote it before the rename
    old, new = load_segmenter(tmp_path / "old.pt"), load_segmenter(tmp_path / "run" / "checkpoints" / "last.pt")
    assert old.config == new.config and old.config.model.weights_backbone == "none"
    assert all(torch.equal(v, new.model.state_dict()[k]) for k, v in old.model.state_dict().items())
