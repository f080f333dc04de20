"""Segmentation training on the engine: one short run of each stage, expert freezing, parameter groups, the model
builder from checkpoints, and every shipped segmentation config."""

from __future__ import annotations

import csv
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from depthseg.data.layout import DatasetLayout
from depthseg.engine.config import load_config
from depthseg.engine.trainer import fit
from depthseg.errors import DepthsegError
from depthseg.segmentation.checkpoint import load_segmenter
from depthseg.segmentation.config import SegConfig
from depthseg.segmentation.tasks import SegmentationTask
from tests.seg_fixtures import make_tiny_layout

REPO = Path(__file__).resolve().parent.parent
NOT_SEG = ("toy.yaml", "scadc_kitti.yaml", "scadc_synth.yaml", "kitti.yaml")  # train-toy's, train-depth's, run's
SEG_CONFIGS = sorted(p for p in (REPO / "configs").glob("*.yaml") if p.name not in NOT_SEG)
_TINY = ["model.width=0.25", "model.dropout=0.0", "augment.resize=1.0", "augment.scale=[0.9,1.1]",
         "augment.crop=[32,64]", "augment.val_size=[48,96]", "train.batch_size=2", "train.workers=0",
         "train.steps=2", "train.val_every=2", "train.checkpoint_every=0", "train.progress=false",
         "train.log_every=1", "train.device=cpu"]


def _scalars(run: Path) -> dict[str, list[float]]:
    """``scalars.csv`` (rows of step, name, value) as name -> values in step order."""
    out: dict[str, list[float]] = {}
    for row in csv.DictReader((run / "scalars.csv").open()):
        out.setdefault(row["name"], []).append(float(row["value"]))
    return out


def _config(tmp_path: Path, name: str, out: str, *extra: str) -> SegConfig:
    return load_config(SegConfig, REPO / "configs" / name,
                       [*_TINY, f"data.root={tmp_path / 'data'}", f"train.output_dir={tmp_path / out}", *extra])


@pytest.fixture(scope="module")
def experts(tmp_path_factory):
    """Two stage-1 runs (RGB; HHA of sgbm) of two steps each on the tiny dataset: their best.pt paths."""
    torch.set_num_threads(1)
    tmp = tmp_path_factory.mktemp("seg")
    make_tiny_layout(tmp / "data")
    paths = {}
    for name, out in (("adapnet_rgb_synth.yaml", "rgb"), ("adapnet_depth_synth.yaml", "depth")):
        cfg = _config(tmp, name, out)
        result = fit(SegmentationTask(cfg), cfg, log=lambda _: None)
        assert result.exit_code == 0
        assert result.best is not None and result.best.is_file()
        paths[out] = result.best
    return tmp, paths


def test_stage1_runs_validate_and_rebuild(experts):
    tmp, paths = experts
    scalars = _scalars(tmp / "rgb")
    assert "val/miou" in scalars and 0.0 <= scalars["val/miou"][-1] <= 1.0 and "val/pixel_accuracy" in scalars
    seg = load_segmenter(paths["depth"])
    assert seg.modality == "depth" and seg.depth_source == "sgbm" and seg.encoding.name == "hha"
    sample = seg.dataset(tmp / "data", "val")[0]
    with torch.no_grad():
        logits = seg({k: v[None] for k, v in sample.items()})
    assert logits.shape == (1, 19, 48, 96) and torch.isfinite(logits).all()
    assert seg.inputs == ("depth",) and seg.architecture.input_channels(seg.config) == (3,)
    ckpt = torch.load(paths["depth"], weights_only=True)  # weights that do not fit the config: one line, a key
    ckpt["config"]["model"]["width"] = 0.5
    torch.save(ckpt, tmp / "bad_width.pt")
    with pytest.raises(DepthsegError, match=r"bad_width.pt: its weights do not fit the AdapNet\+\+ of its config "
                                            r"\(size mismatch for encoder.body.conv1.weight"):
        load_segmenter(tmp / "bad_width.pt")


def _encoders(model):
    return {k: v.clone() for k, v in model.state_dict().items() if k.startswith(("rgb_encoder.", "depth_encoder."))}


def test_stage2_frozen_experts_stay_unchanged(experts):
    tmp, paths = experts
    cfg = _config(tmp, "ssma_synth.yaml", "ssma", f"fusion.rgb_checkpoint={paths['rgb']}",
                  f"fusion.depth_checkpoint={paths['depth']}", "fusion.experts=frozen")
    result = fit(SegmentationTask(cfg), cfg, log=lambda _: None)
    assert result.exit_code == 0
    trained = load_segmenter(tmp / "ssma" / "checkpoints" / "last.pt").model
    rgb = load_segmenter(paths["rgb"]).model.state_dict()
    depth = load_segmenter(paths["depth"]).model.state_dict()
    for key, value in _encoders(trained).items():  # weights and BatchNorm statistics as the experts had them
        prefix, rest = key.split(".", 1)
        source = rgb if prefix == "rgb_encoder" else depth
        assert torch.equal(value, source["encoder." + rest]), key


def test_stage2_decoder_init_starts_from_the_rgb_experts_decoder(experts):
    from depthseg.engine.checkpoint import apply_init_source

    tmp, paths = experts
    rgb = load_segmenter(paths["rgb"]).model.state_dict()
    for init, same in (("rgb", True), ("none", False)):
        cfg = _config(tmp, "ssma_synth.yaml", f"ssma_dec_{init}", f"fusion.rgb_checkpoint={paths['rgb']}",
                      f"fusion.depth_checkpoint={paths['depth']}", f"fusion.decoder_init={init}")
        task = SegmentationTask(cfg)
        model = task.build_model()
        taken: dict[str, str] = {}
        for source in task.init_sources():
            apply_init_source(model, source, taken)
        state = model.state_dict()
        decoder = [k for k in rgb if k.startswith("decoder.") and k.endswith("weight")]
        assert decoder and all(torch.equal(state[k], rgb[k]) == same for k in decoder), init
        assert any(k.startswith("decoder.gate_") for k in state)  # SSMA's own skip gates start new


def test_stage2_finetune_groups_and_lower_lr(experts):
    tmp, paths = experts
    cfg = _config(tmp, "ssma_synth.yaml", "ssma_ft", f"fusion.rgb_checkpoint={paths['rgb']}",
                  f"fusion.depth_checkpoint={paths['depth']}", "fusion.experts=finetune",
                  "fusion.expert_lr_scale=0.1")
    task = SegmentationTask(cfg)
    model = task.build_model()
    groups = {g["name"]: g for g in task.param_groups(model)}
    assert groups["experts"]["lr_scale"] == 0.1 and groups["fusion_decoder"]["lr_scale"] == 1.0
    n = sum(p.numel() for g in groups.values() for p in g["params"])
    assert n == sum(p.numel() for p in model.parameters())
    result = fit(task, cfg, log=lambda _: None)
    assert result.exit_code == 0
    scalars = _scalars(tmp / "ssma_ft")
    lr = list(zip(scalars["lr/experts"], scalars["lr/fusion_decoder"]))
    assert lr and all(abs(e - 0.1 * f) < 1e-12 for e, f in lr)


def test_stage2_refuses_mismatched_experts(experts):
    tmp, paths = experts
    with pytest.raises(DepthsegError, match="cannot initialise the depth expert: it is a adapnet_pp on rgb"):
        SegmentationTask(_config(tmp, "ssma_synth.yaml", "bad", f"fusion.rgb_checkpoint={paths['rgb']}",
                                 f"fusion.depth_checkpoint={paths['rgb']}"))
    with pytest.raises(DepthsegError, match="depth encoding differs"):
        SegmentationTask(_config(tmp, "ssma_synth.yaml", "bad", f"fusion.depth_checkpoint={paths['depth']}",
                                 "fusion.rgb_checkpoint=", "depth.name=jet"))


def test_init_checkpoint_starts_from_trained_weights(experts):
    tmp, paths = experts
    cfg = _config(tmp, "adapnet_rgb_synth.yaml", "init", f"model.init_checkpoint={paths['rgb']}",
                  "train.steps=1", "train.val_every=0", "train.monitor=")
    task = SegmentationTask(cfg)
    assert [s.key_map for s in task.init_sources()] == [{"": ""}]
    with pytest.raises(DepthsegError, match="model.input 'rgb' != 'depth'"):
        SegmentationTask(_config(tmp, "adapnet_depth_synth.yaml", "init2", f"model.init_checkpoint={paths['rgb']}"))


def test_loss_terms_and_ignore():
    from depthseg.segmentation.losses import SegmentationLoss

    logits = torch.zeros(1, 19, 2, 2, requires_grad=True)
    label = torch.tensor([[[0, 255], [255, 255]]])
    out = SegmentationLoss()({"out": logits, "aux_4": logits, "aux_8": logits}, label)
    expected = torch.log(torch.tensor(19.0))
    assert torch.allclose(out["ce"], expected) and torch.allclose(out["total"], expected * 2.1)


def test_val_metric_leaves_absent_classes_out():
    from depthseg.segmentation.tasks import SegmentationTask

    metrics = SegmentationTask.val_metrics(SimpleNamespace(cfg=SimpleNamespace(model=SimpleNamespace(num_classes=19))))
    assert set(metrics) == {"miou", "pixel_accuracy"}
    for m in metrics.values():
        m.update(torch.tensor([[0, 0, 1, 1]]), torch.tensor([[0, 1, 1, 255]]))
    # class 0: tp 1, union 2 -> 0.5; class 1: tp 1, union 2 -> 0.5 (pred 1 on an ignored pixel counts nowhere)
    assert abs(metrics["miou"].compute().item() - 0.5) < 1e-9
    assert abs(metrics["pixel_accuracy"].compute().item() - 2 / 3) < 1e-9


def test_every_shipped_config_loads():
    assert len(SEG_CONFIGS) >= 9
    for path in SEG_CONFIGS:
        cfg = load_config(SegConfig, path, [])
        assert cfg.train.monitor == "val/miou", path.name
        if cfg.model.arch != "scadc_ssma":
            assert (cfg.modality == "rgb") == (cfg.data.depth_source == ""), path.name


def test_stage3_scadc_feeds_ssma_end_to_end(experts):
    from scadc import build_scadc

    tmp, paths = experts
    base = _config(tmp, "scadc_ssma_synth.yaml", "s3")
    scadc_state = tmp / "scadc_state.pt"
    torch.save(build_scadc(base.joint.scadc).state_dict(), scadc_state)  # a plain state dict, as converted
    cfg = _config(tmp, "scadc_ssma_synth.yaml", "s3", f"joint.scadc_checkpoint={scadc_state}")
    task = SegmentationTask(cfg)
    sample = task.train_dataset()[0]
    assert {"rgb", "stereo", "lidar", "sparse", "depth_gt", "label"} <= set(sample)
    assert sample["stereo"].shape == (1, 32, 64) and "depth" not in sample
    result = fit(task, cfg, log=lambda _: None)
    assert result.exit_code == 0
    scalars = _scalars(tmp / "s3")
    assert {"train/seg/ce", "train/depth/total", "val/miou"} <= set(scalars)
    trained = load_segmenter(tmp / "s3" / "checkpoints" / "last.pt")
    start = torch.load(scadc_state, weights_only=True)
    moved = [k for k, v in trained.model.scadc.state_dict().items() if not torch.equal(v, start[k])]
    assert moved  # the segmentation and depth losses reached SCADC's weights
    batch = {k: v[None] for k, v in trained.dataset(tmp / "data", "val")[0].items()}
    with torch.no_grad():
        logits = trained(batch)
    assert logits.shape == (1, 19, 48, 96)
    # evaluate-seg's predictor reads the same raw maps from the dataset and gives the same labels
    from depthseg.segmentation.inference import load_predictor

    segmenter = load_predictor(tmp / "s3" / "checkpoints" / "last.pt")
    assert segmenter.needs_completion_maps and not segmenter.needs_depth
    layout = DatasetLayout(tmp / "data")
    pred = segmenter(layout, layout.read_split("val")[0], (48, 96))
    agree = (torch.from_numpy(pred).long() == logits[0].argmax(0)).float().mean()
    assert agree > 0.95, float(agree)
    with pytest.raises(DepthsegError, match="stage-3 model"):
        from depthseg.segmentation.predict import predict_images

        predict_images(segmenter, [tmp / "x.png"], tmp / "pred")
    stage2 = tmp / "ssma" / "checkpoints" / "last.pt"  # the HHA SSMA of test_stage2_frozen_experts_stay_unchanged
    if stage2.is_file():
        with pytest.raises(DepthsegError, match="trained on hha, this network encodes SCADC's depth as jet"):
            SegmentationTask(_config(tmp, "scadc_ssma_synth.yaml", "s3b", f"joint.ssma_checkpoint={stage2}"))
    with pytest.raises(DepthsegError, match="needs jet or depth"):
        _config(tmp, "scadc_ssma_synth.yaml", "s3c", "depth.name=hha")
