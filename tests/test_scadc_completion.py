"""SCADC in the system: training samples, the leakage rule, the task, train-depth, the scadc source, the confidence
summary and the export spec (tiny datasets in tmp_path)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from depthseg.completion.data import ScadcDataConfig, ScadcFrames, training_frames
from depthseg.completion.task import ScadcTask, ScadcTrainConfig
from depthseg.data.layout import DatasetLayout
from depthseg.depth.confidence import guide_map, report_confidence
from depthseg.depth.generate import write_depth_maps
from depthseg.depth.registry import build_source
from depthseg.depth.scadc_source import decode_confidence, encode_confidence
from depthseg.engine.config import TrainConfig, load_config
from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_json, atomic_write_png
from depthseg.io.depth_png import write_depth_png
from scadc import SCADCConfig, build_scadc
from scadc.losses import guide_confidence

REPO = Path(__file__).resolve().parent.parent
H, W = 40, 64
TINY = SCADCConfig(width=4, apc_width=4, stages=2, confidence="sigmoid", sparsity_normalised=True,
                   residual_heads=True, guide_sigma=0.85, confidence_loss="all")


def make_dataset(root: Path, drives=("2011_09_26_drive_0001_sync", "2011_09_26_drive_0002_sync"), per_drive=3):
    """A dataset layout with sgbm/ipbasic maps, sparse lidar and dense ground truth; val = the second drive."""
    rng = np.random.default_rng(0)
    ids = {"train": [], "val": []}
    for d, drive in enumerate(drives):
        for k in range(per_drive):
            fid = f"{d:04d}{k:02d}_10"
            gt = (10 + 20 * rng.random((H, W))).astype(np.float32)
            sparse = np.where(rng.random((H, W)) < 0.2, gt, 0).astype(np.float32)
            sparse[: H // 3] = 0
            write_depth_png(root / "dense" / f"{fid}.png", gt)
            lidar_gt = gt.copy()
            lidar_gt[: H // 3] = 0  # lidar ground truth stops at the lidar's reach
            write_depth_png(root / "groundtruth" / f"{fid}.png", lidar_gt)
            atomic_write_png(root / "image_2" / f"{fid}.png", np.full((H, W, 3), 128, np.uint8))
            write_depth_png(root / "velodyne_raw" / f"{fid}.png", sparse)
            write_depth_png(root / "depth" / "sgbm" / f"{fid}.png", gt + rng.normal(0, 1, gt.shape).astype(np.float32))
            write_depth_png(root / "depth" / "ipbasic" / f"{fid}.png", gt + 0.2)
            atomic_write_json(root / "calib" / f"{fid}.json",
                              {"K": [[50.0, 0, 32], [0, 50.0, 20], [0, 0, 1]], "baseline": 0.54,
                               "image_size": [W, H], "source": {"drive": drive}})
            ids["train" if d == 0 else "val"].append(fid)
    (root / "splits").mkdir(parents=True)
    for split, names in ids.items():
        (root / "splits" / f"{split}.txt").write_text("\n".join(names) + "\n")
    return ids


def data_config(root: Path, **kw) -> ScadcDataConfig:
    base = dict(root=str(root), stereo="sgbm", lidar="ipbasic", target="dense", resize=(0, 0), crop=(32, 48),
                scale_min=1.0, scale_max=1.5, rotate_deg=5.0)
    return ScadcDataConfig(**{**base, **kw})


def test_sample_record_and_determinism(tmp_path):
    make_dataset(tmp_path)
    ds = ScadcFrames(data_config(tmp_path), "train", train=True, guide_sigma=0.85)
    assert len(ds) == 3
    np.random.seed(7)
    a = ds[0]
    np.random.seed(7)
    b = ds[0]
    assert set(a) == {"stereo", "lidar", "sparse", "target", "guide", "upper"}
    for k in a:
        assert a[k].shape == (1, 32, 48) and torch.equal(a[k], b[k])
    assert a["upper"].dtype == torch.bool and a["stereo"].dtype == torch.float32
    assert torch.allclose(a["guide"], guide_confidence(a["sparse"], 0.85))
    val = ScadcFrames(data_config(tmp_path), "val", train=False)
    assert len(val) == 3 and val[0]["target"].shape == (1, 32, 48)


def test_scale_divides_depths_and_sparse_stays_sparse(tmp_path):
    make_dataset(tmp_path)
    cfg = data_config(tmp_path, scale_min=1.5, scale_max=1.5, rotate_deg=0.0, flip=False)
    raw = ScadcFrames(cfg, "train", train=True).read_maps(0)
    s = ScadcFrames(cfg, "train", train=True)[0]
    values = s["sparse"][s["sparse"] > 0].numpy() * 1.5
    assert np.isin(np.round(values, 2), np.round(raw["sparse"][raw["sparse"] > 0], 2)).all()  # nearest: no blend
    assert float(s["target"].max()) <= raw["target"].max() / 1.5 + 1e-3


def test_max_target_depth_leaves_far_targets_unscored(tmp_path):
    make_dataset(tmp_path)  # ground truth 10..30 m
    full = ScadcFrames(data_config(tmp_path), "train", train=False).read_maps(0)
    capped = ScadcFrames(data_config(tmp_path, max_target_depth=20.0), "train", train=False).read_maps(0)
    far = full["target"] > 20.0
    assert far.any() and (~far).any()
    assert (capped["target"][far] == 0).all() and np.array_equal(capped["target"][~far], full["target"][~far])
    assert np.array_equal(capped["stereo"], full["stereo"])  # inputs untouched


def test_validation_drives_are_excluded_from_training(tmp_path):
    ids = make_dataset(tmp_path)
    layout = DatasetLayout(tmp_path)
    # a training split that also lists validation-drive frames: they must be dropped
    (tmp_path / "splits" / "train.txt").write_text("\n".join(ids["train"] + ids["val"]) + "\n")
    assert training_frames(layout, "train") == (ids["train"] + ids["val"], 0)  # no val_drives.txt: all
    (tmp_path / "splits" / "val_drives.txt").write_text("2011_09_26_drive_0002_sync\n")
    kept, excluded = training_frames(layout, "train")
    assert kept == ids["train"] and excluded == 3
    ds = ScadcFrames(data_config(tmp_path), "train", train=True)
    assert ds.ids == ids["train"] and ds.excluded == 3


def test_missing_input_maps_are_named(tmp_path):
    ids = make_dataset(tmp_path)
    (tmp_path / "depth" / "sgbm" / f"{ids['train'][1]}.png").unlink()
    with pytest.raises(DepthsegError, match="sgbm.*missing"):
        ScadcFrames(data_config(tmp_path), "train", train=True)
    with pytest.raises(DepthsegError, match="multiples of 4"):
        ScadcFrames(data_config(tmp_path, crop=(30, 48)), "val", train=False)


def test_task_step_and_validation(tmp_path):
    make_dataset(tmp_path)
    cfg = ScadcTrainConfig(model=TINY, data=data_config(tmp_path))
    task = ScadcTask(cfg)
    model = task.build_model()
    batch = torch.utils.data.default_collate([task.train_dataset()[i] for i in range(2)])
    terms = task.training_step(model, batch)
    assert set(terms) == {"total", "l1", "l2", "lc"} and terms["total"].requires_grad
    terms["total"].backward()
    metrics = task.val_metrics()
    vbatch = torch.utils.data.default_collate([task.val_dataset()[i] for i in range(3)])
    with torch.no_grad():
        task.validation_step(model.eval(), vbatch, metrics)
    rmse = metrics["rmse"].compute()
    assert set(rmse) == {"all", "lower", "upper"} and all(torch.isfinite(v) for v in rmse.values())
    # an untrained residual model is D_f = 0.5 * (stereo + lidar): its RMSE lies between the inputs'
    assert float(metrics["rmse_lidar"].compute()["all"]) <= float(rmse["all"]) + 1e-3
    assert set(metrics["confidence"].compute()) == {"std", "mean", "lower", "upper"}


def test_shipped_configs_load():
    configs = [REPO / "configs" / name for name in ("scadc_kitti.yaml", "scadc_synth.yaml")]  # train-depth's
    for path in configs:
        cfg = load_config(ScadcTrainConfig, path)
        assert isinstance(cfg.model, SCADCConfig)
    kitti = load_config(ScadcTrainConfig, REPO / "configs" / "scadc_kitti.yaml")
    # the released network, plus the hole fill (a no-op for the dense maps it was released with)
    assert kitti.model.fill_holes and dataclasses.replace(kitti.model, fill_holes=False) == SCADCConfig()
    assert kitti.train.lr == 1e-3 and kitti.train.batch_size == 4


def _checkpoint(tmp_path: Path, root: Path) -> Path:
    cfg = ScadcTrainConfig(train=TrainConfig(), model=TINY, data=data_config(root, resize=(32, 48), crop=(32, 48)))
    torch.manual_seed(0)
    model = build_scadc(TINY)
    with torch.no_grad():  # a non-zero correction, so that the resize path is exercised
        for head in model.heads:
            head[-1].bias.fill_(0.5)
    path = tmp_path / "last.pt"
    torch.save({"model": model.state_dict(), "config": json.loads(json.dumps(dataclasses.asdict(cfg))), "step": 1},
               path)
    return path


def test_scadc_source_writes_depth_and_confidence(tmp_path):
    root = tmp_path / "data"
    ids = make_dataset(root)
    ckpt = _checkpoint(tmp_path, root)
    source = build_source(f"scadc:checkpoint={ckpt}")
    assert source.name == "scadc" and source.requires == ("sgbm", "ipbasic")
    layout = DatasetLayout(root)
    write_depth_maps(layout, source, ids["val"], progress=False)
    conf_png = root / "depth" / "scadc-confidence" / f"{ids['val'][0]}.png"
    assert (root / "depth" / "scadc" / f"{ids['val'][0]}.png").is_file() and conf_png.is_file()
    from depthseg.io.images import read_png_unchanged

    values = read_png_unchanged(conf_png)
    assert values.dtype == np.uint16 and values.shape == (H, W)
    summary = report_confidence(layout, ["sgbm", "scadc"], ids["val"], tmp_path / "eval")
    assert list(summary) == ["scadc"] and 0 <= summary["scadc"]["mean"] <= 1
    assert (tmp_path / "eval" / "confidence_scadc.png").is_file()
    assert (tmp_path / "eval" / "confidence.json").is_file()
    named = build_source(f"scadc:checkpoint={ckpt},lidar=sgbm,name=mine")
    assert named.name == "mine" and named.requires == ("sgbm", "sgbm")


def test_scadc_source_output_is_bounded_by_the_network_around_each_pixel(tmp_path):
    """A checkpoint trained at another size: the full-size fusion keeps the inputs' detail but never leaves the
    range of the network's own output over the 3x3 low-resolution pixels around each pixel."""
    import cv2

    from depthseg.completion.task import load_trained
    from depthseg.depth.frame import load_frame

    root = tmp_path / "data"
    ids = make_dataset(root)
    ckpt = _checkpoint(tmp_path, root)
    source = build_source(f"scadc:checkpoint={ckpt}")
    frame = load_frame(DatasetLayout(root), ids["val"][0], inputs=source.requires)
    stereo = frame.inputs["sgbm"].copy()
    stereo[:, W // 2 + 1:] += 40.0  # a far wall right of an edge that falls between the low-resolution pixels
    frame = dataclasses.replace(frame, inputs={"sgbm": stereo, "ipbasic": frame.inputs["ipbasic"]})
    depth = source.compute(frame)
    model, _ = load_trained(ckpt)
    small = [cv2.resize(m, (48, 32), interpolation=cv2.INTER_NEAREST) for m in (stereo, frame.inputs["ipbasic"],
                                                                               frame.sparse_depth)]
    with torch.no_grad():
        net = model.eval()(*(torch.from_numpy(m)[None, None] for m in small)).depth[0, 0].numpy()
    box = np.ones((3, 3), np.uint8)
    lo = cv2.resize(cv2.erode(net, box), (W, H), interpolation=cv2.INTER_NEAREST)
    hi = cv2.resize(cv2.dilate(net, box), (W, H), interpolation=cv2.INTER_NEAREST)
    assert (depth >= lo - 1e-3).all() and (depth <= hi + 1e-3).all()
    assert not np.allclose(depth, cv2.resize(net, (W, H), interpolation=cv2.INTER_LINEAR), atol=0.05)  # detail kept


def test_scadc_source_refusals(tmp_path):
    with pytest.raises(DepthsegError, match="exactly one"):
        build_source("scadc")
    missing = build_source(f"scadc:official={tmp_path / 'none.pth'}")  # named without its weights (run --plan)
    assert missing.name == "scadc-official"
    with pytest.raises(DepthsegError, match="none.pth: official file not found"):
        missing.bind(None)  # write_depth_maps binds before its first frame
    bad = tmp_path / "bad.pt"
    torch.save({"x": torch.zeros(1)}, bad)
    with pytest.raises(DepthsegError, match="not a depthseg train-depth checkpoint"):
        build_source(f"scadc:checkpoint={bad}").bind(None)
    with pytest.raises(DepthsegError, match="unknown option"):
        build_source(f"scadc:checkpoint={bad},sigma=1")


def test_confidence_codec_and_guide_twin():
    c = np.array([[0.0, 0.25, 1.0]], np.float32)
    assert np.allclose(decode_confidence(encode_confidence(c)), c, atol=1e-5)
    sparse = np.zeros((6, 7), np.float32)
    sparse[2, 3] = 4.0
    sparse[4, 1] = 9.0
    assert np.allclose(guide_map(sparse, 0.6), guide_confidence(torch.from_numpy(sparse), 0.6).numpy(), atol=1e-6)


def test_synthetic_presets_train_on_lidar_ground_truth_and_never_read_dense(tmp_path, capsys):
    """The synthetic SCADC preset (and the demo's SCADC stage) trains the KITTI way: targets are the lidar ground
    truth; with the dense ground truth removed from the dataset, its training still runs."""
    from depthseg.cli import main
    from depthseg.pipeline.demo import PRESETS, demo_stages

    assert load_config(ScadcTrainConfig, REPO / "configs" / "scadc_synth.yaml").data.target == "groundtruth"
    stage = next(s for s in demo_stages(Path("/x"), PRESETS["default"], 0, 1) if s.name == "train-scadc")
    overrides = [a for a in stage.argv[3:] if "=" in a]
    assert load_config(ScadcTrainConfig, stage.argv[2], overrides).data.target == "groundtruth"
    make_dataset(tmp_path / "data")
    import shutil

    shutil.rmtree(tmp_path / "data" / "dense")
    status = main(["train-depth", "--config", str(REPO / "configs" / "scadc_synth.yaml"),
                   f"data.root={tmp_path / 'data'}", f"train.output_dir={tmp_path / 'run'}", "train.steps=2",
                   "train.batch_size=2", "train.progress=false", "train.val_every=2", "data.resize=[32, 48]",
                   "data.crop=[32, 48]", "model.width=4", "model.apc_width=4"])
    assert status == 0, capsys.readouterr().err
    state = torch.load(tmp_path / "run" / "checkpoints" / "last.pt", weights_only=True)
    assert state["config"]["data"]["target"] == "groundtruth"
    # the same run with the oracle targets needs the dense maps, and says so
    status = main(["train-depth", "--config", str(REPO / "configs" / "scadc_synth.yaml"),
                   f"data.root={tmp_path / 'data'}", f"train.output_dir={tmp_path / 'run2'}", "train.steps=2",
                   "train.batch_size=2", "train.progress=false", "data.resize=[32, 48]", "data.crop=[32, 48]",
                   "model.width=4", "model.apc_width=4", "data.target=dense"])
    assert status == 2 and "dense" in capsys.readouterr().err


def test_train_depth_command_instant(tmp_path):
    from depthseg.cli import main

    make_dataset(tmp_path / "data")
    status = main(["train-depth", "--config", str(REPO / "configs" / "scadc_synth.yaml"),
                   f"data.root={tmp_path / 'data'}", f"train.output_dir={tmp_path / 'run'}", "train.steps=2",
                   "train.batch_size=2", "train.progress=false", "train.log_every=1", "train.val_every=2",
                   "data.resize=[32, 48]", "data.crop=[32, 48]", "model.width=4", "model.apc_width=4",
                   "post.recalibrate_bn=true"])
    assert status == 0
    state = torch.load(tmp_path / "run" / "checkpoints" / "last.pt", weights_only=True)
    assert state["config"]["model"]["width"] == 4 and state["step"] == 2
    recal = torch.load(tmp_path / "run" / "checkpoints" / "recalibrated.pt", weights_only=True)
    assert recal["recalibrated_on"] == 3 and recal["config"] == state["config"]  # post.recalibrate_bn
    bn = "stem.conv1.1.running_mean"
    assert not torch.equal(recal["model"][bn], state["model"][bn])
    scalars = (tmp_path / "run" / "scalars.csv").read_text()
    for name in ("train/l1", "train/lc", "val/rmse/lower", "val/rmse/upper", "val/rmse_lidar/upper",
                 "val/confidence/std"):
        assert f",{name}," in scalars, name


def test_export_parts(tmp_path):
    from depthseg.completion.export import scadc_onnx_parts

    ckpt = torch.load(_checkpoint(tmp_path, tmp_path), weights_only=True)
    module, inputs, names, axes = scadc_onnx_parts(ckpt)
    depth, conf = module(*inputs)
    assert names == ("stereo", "lidar", "sparse") and set(axes) == {*names, "depth", "confidence"}
    assert depth.shape == inputs[0].shape and conf.shape == inputs[0].shape
    with pytest.raises(DepthsegError, match="train-depth checkpoint"):
        scadc_onnx_parts({"model": {}})
