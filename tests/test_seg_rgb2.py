"""The RGB-only control of the RGB vs RGB-D experiment (``fusion.second_input: rgb``): SSMA from two RGB experts of
different seeds, the second in the depth branch reading the image; trained by the real ``train-seg`` command line,
scored by ``evaluate-seg`` and ``predict`` without depth."""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import pytest
import torch

from depthseg.cli import main
from depthseg.data.layout import DatasetLayout
from depthseg.engine.config import ConfigError, config_to_dict, load_config
from depthseg.engine.trainer import fit
from depthseg.errors import DepthsegError
from depthseg.segmentation.checkpoint import load_segmenter
from depthseg.segmentation.config import SegConfig
from depthseg.segmentation.inference import load_predictor
from depthseg.segmentation.tasks import SegmentationTask
from tests.seg_fixtures import make_tiny_layout
from tests.test_seg_tasks import _TINY, REPO

SSMA = str(REPO / "configs" / "ssma_synth.yaml")


def _rgb2_overrides(data: Path, out: Path, a: Path, b: Path) -> list[str]:
    """The control's train-seg overrides (besides the tiny-run ones): two RGB experts, no depth source."""
    return [f"data.root={data}", f"train.output_dir={out}", "fusion.second_input=rgb", "data.depth_source=",
            f"fusion.rgb_checkpoint={a}", f"fusion.depth_checkpoint={b}", "fusion.experts=frozen"]


@pytest.fixture(scope="module")
def rgb2(tmp_path_factory):
    """Two RGB experts (seeds 0 and 1, two steps each) and the SSMA of both trained by `depthseg train-seg`:
    ``(tmp, data, expert checkpoints, the control's run folder)``."""
    torch.set_num_threads(1)
    tmp = tmp_path_factory.mktemp("rgb2")
    data = make_tiny_layout(tmp / "data")
    experts = []
    for seed in (0, 1):
        cfg = load_config(SegConfig, REPO / "configs" / "adapnet_rgb_synth.yaml",
                          [*_TINY, f"data.root={data}", f"train.output_dir={tmp / f'rgb{seed}'}", f"train.seed={seed}"])
        result = fit(SegmentationTask(cfg), cfg, log=lambda _: None)
        assert result.exit_code == 0 and result.best is not None
        experts.append(result.best)
    run = tmp / "ssma_rgb2"
    assert main(["train-seg", "--config", SSMA, *_TINY, *_rgb2_overrides(data, run, *experts)]) == 0
    return tmp, data, experts, run


def _encoder(state: dict, prefix: str) -> dict:
    return {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}


def test_both_encoders_are_their_rgb_experts(rgb2):
    _, _, (a, b), run = rgb2
    seg = load_segmenter(run / "checkpoints" / "last.pt")
    assert seg.config.fusion.second_input == "rgb" and seg.modality == "rgb" and seg.depth_source == ""
    assert seg.model.depth_encoder.body.conv1.in_channels == 3
    state = seg.model.state_dict()
    experts = [_encoder(load_segmenter(p).model.state_dict(), "encoder.") for p in (a, b)]
    assert any(not torch.equal(experts[0][k], experts[1][k]) for k in experts[0])  # two seeds, two experts
    for prefix, expert in (("rgb_encoder.", experts[0]), ("depth_encoder.", experts[1])):
        encoder = _encoder(state, prefix)  # weights and BatchNorm statistics as the frozen expert had them
        assert encoder.keys() == expert.keys()
        assert all(torch.equal(v, expert[k]) for k, v in encoder.items()), prefix


def test_reads_no_depth(rgb2):
    tmp, data, (a, b), run = rgb2
    cfg = load_config(SegConfig, SSMA, [*_TINY, *_rgb2_overrides(data, tmp / "unused", a, b)])
    assert cfg.modality == "rgb"
    sample = SegmentationTask(cfg).train_dataset()[0]
    assert "depth" not in sample and sample["rgb"].shape[0] == 3
    # without depth/ and calib/ the dataset, the model and evaluate-seg see the same frames and give the same labels
    bare = tmp / "bare"
    shutil.copytree(data, bare, ignore=shutil.ignore_patterns("depth", "calib"))
    ckpt = run / "checkpoints" / "last.pt"
    seg = load_segmenter(ckpt)
    batch = {k: v[None] for k, v in seg.dataset(bare, "val")[0].items()}
    assert "depth" not in batch
    with torch.no_grad():
        logits = seg(batch)
        assert torch.equal(logits, seg.model(batch["rgb"], batch["rgb"])["out"])
    predictor = load_predictor(ckpt)
    assert not predictor.needs_depth and predictor.info["modality"] == "rgb"
    frame = DatasetLayout(data).read_split("val")[0]
    assert (predictor(DatasetLayout(bare), frame, (48, 96)) == logits[0].argmax(0).numpy()).mean() > 0.95
    for root in (data, bare):
        assert main(["evaluate-seg", "--checkpoint", str(ckpt), "--data", str(root), "--out",
                     str(tmp / f"eval_{root.name}")]) == 0
    full, no_depth = (json.loads((tmp / f"eval_{r.name}" / "metrics.json").read_text()) for r in (data, bare))
    assert full["confusion"] == no_depth["confusion"]


def test_evaluate_and_predict_refuse_depth(rgb2, capsys):
    tmp, data, _, run = rgb2
    ckpt = str(run / "checkpoints" / "best.pt")
    out = tmp / "eval"
    assert main(["evaluate-seg", "--checkpoint", ckpt, "--data", str(data), "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["depth"] is None and m["encoding"] is None and 0.0 <= m["miou"] <= 1.0
    assert m["model"]["arch"] == "ssma" and m["model"]["modality"] == "rgb" and m["model"]["second_input"] == "rgb"
    assert m["model"]["depth_source"] is None
    capsys.readouterr()
    assert main(["evaluate-seg", "--checkpoint", ckpt, "--data", str(data), "--out", str(tmp / "eval_d"),
                 "--depth", "sgbm"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "the model reads no depth" in err and "--depth sgbm would not be used" in err
    assert main(["predict", "--checkpoint", ckpt, "--images", str(data / "image_2"), "--out",
                 str(tmp / "pred_d"), "--depth", str(data / "depth" / "sgbm")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "the model reads no depth" in err
    assert main(["predict", "--checkpoint", ckpt, "--images", str(data / "image_2"), "--out",
                 str(tmp / "pred")]) == 0
    assert len(list((tmp / "pred" / "pred").glob("*.png"))) == 5


def test_contradictory_configs_are_refused(rgb2):
    tmp, data, (a, b), _ = rgb2
    base = [*_TINY, f"data.root={data}", f"train.output_dir={tmp / 'bad'}"]
    with pytest.raises(ConfigError, match=r"data.depth_source: an SSMA with fusion.second_input rgb reads no depth"):
        load_config(SegConfig, SSMA, [*base, "fusion.second_input=rgb"])  # ssma_synth.yaml names sgbm
    with pytest.raises(ConfigError, match="second_input=rgb: only an SSMA .model.arch ssma. has a second branch"):
        load_config(SegConfig, REPO / "configs" / "adapnet_rgb_synth.yaml", [*base, "fusion.second_input=rgb"])
    # a depth expert (its config is all check_expert reads) in the second branch of the control
    depth_cfg = load_config(SegConfig, REPO / "configs" / "adapnet_depth_synth.yaml", [*base, "data.depth_source=sgbm"])
    fake = tmp / "depth_expert.pt"
    torch.save({"model": {}, "config": config_to_dict(depth_cfg)}, fake)
    with pytest.raises(DepthsegError, match="cannot initialise the depth expert: it is a adapnet_pp on depth, not an "
                                            "AdapNet.. on rgb .with fusion.second_input rgb"):
        SegmentationTask(load_config(SegConfig, SSMA, [*_TINY, *_rgb2_overrides(data, tmp / "bad", a, fake)]))
    with pytest.raises(DepthsegError, match=r"model.width 0.25 != 0.5"):
        SegmentationTask(load_config(SegConfig, SSMA, [*_TINY, *_rgb2_overrides(data, tmp / "bad", a, b),
                                                       "model.width=0.5"]))
    # the RGB-D SSMA given a second RGB expert says which switch makes the control
    with pytest.raises(DepthsegError, match=r"two RGB experts need fusion.second_input=rgb"):
        SegmentationTask(load_config(SegConfig, SSMA, [*base, f"fusion.rgb_checkpoint={a}",
                                                       f"fusion.depth_checkpoint={b}"]))


@pytest.mark.skipif(not all(importlib.util.find_spec(m) for m in ("onnx", "onnxscript")),
                    reason="onnx/onnxscript not installed")
def test_export_has_one_rgb_input(rgb2, capsys):
    tmp, _, _, run = rgb2
    out = tmp / "rgb2.onnx"
    assert main(["export", "ssma", "--checkpoint", str(run / "checkpoints" / "best.pt"), "--out", str(out),
                 "--size", "48x96"]) == 0
    printed = capsys.readouterr().out
    assert "SSMA reading rgb and rgb" in printed and "inputs rgb [B,3,H,W])" in printed and out.is_file()
    assert "onnxruntime matches PyTorch" in printed or "not installed" in printed
