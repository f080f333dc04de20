"""The psmnet and ssdc depth sources: ``depthseg depth`` on the tiny synthetic world with the official reference
weights (or freshly built ones in the released layouts when ../shared is absent): one map a frame, batched and
sharded, each map the network's forward on its frame; wrong files as one-line errors, exit 2."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
import torch

from depthseg.cli import main
from depthseg.data.layout import DatasetLayout
from depthseg.data.splits import shard_frames
from depthseg.depth.frame import load_frame
from depthseg.depth.generate import dataset_frames
from depthseg.depth.registry import build_source
from depthseg.geometry.disparity import disparity_to_depth
from depthseg.io.depth_png import encode_depth
from depthseg.io.images import read_png_unchanged

from .input_network_fixtures import psmnet_checkpoint, save_psmnet_checkpoint, ssdc_checkpoint
from .synth_fixtures import tiny_world  # noqa: F401


@pytest.fixture(scope="module")
def dataset(tiny_world, tmp_path_factory):  # noqa: F811
    """The 4-frame Depth Completion layout of the tiny world (image_2, image_3, velodyne_raw, 320x96)."""
    out = tmp_path_factory.mktemp("networks") / "dc"
    assert main(["import-dc", "--velodyne", str(tiny_world / "data_depth_velodyne"), "--annotated",
                 str(tiny_world / "data_depth_annotated"), "--raw", str(tiny_world / "raw"), "--out", str(out)]) == 0
    return DatasetLayout(out)


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    root = tmp_path_factory.mktemp("weights")
    return {"psmnet": psmnet_checkpoint(root / "pretrained_model_KITTI2015.tar"),
            "ssdc": ssdc_checkpoint(root / "model_best.pth.tar")}


def _agrees(png: np.ndarray, expected_m: np.ndarray) -> None:
    """The written map is the forward's, to the PNG's 1/256 m (a batch's float32 rounding may differ from one
    frame's and move a value across a rounding boundary)."""
    want = encode_depth(expected_m).astype(np.int64)
    diff = np.abs(png.astype(np.int64) - want)
    assert diff.max() <= 1 and (diff == 0).mean() > 0.99, (diff.max(), (diff == 0).mean())


def test_psmnet_writes_each_frame_of_its_shard_as_the_networks_disparity_in_depth(dataset, weights, capsys):
    from scadc.inputs.psmnet import load_official_checkpoint, normalize, optimize_for_inference

    spec = f"psmnet:checkpoint={weights['psmnet']},maxdisp=48,batch=2"  # maxdisp 48: a quarter of the 3-D work
    assert main(["depth", "--data", str(dataset.root), "--source", spec, "--shard", "1/2"]) == 0
    assert "depth psmnet-maxdisp-48 (shard 1/2: 2 of 4 frames): 2 written" in capsys.readouterr().out
    folder = dataset.root / "depth" / "psmnet-maxdisp-48"
    ids = shard_frames(dataset_frames(dataset), 1, 2)
    assert sorted(p.stem for p in folder.glob("*.png")) == sorted(ids)
    record = json.loads((folder / "source.json").read_text())
    assert record["kind"] == "psmnet" and record["variant"] == "stackhourglass" and record["maxdisp"] == 48
    assert record["checkpoint"] == "pretrained_model_KITTI2015.tar" and len(record["sha256"]) == 64

    net = optimize_for_inference(load_official_checkpoint(weights["psmnet"], maxdisp=48))  # the source's form
    frame = load_frame(dataset, ids[1])
    left, right = (normalize(torch.from_numpy(im).permute(2, 0, 1)[None]) for im in (frame.rgb_left, frame.rgb_right))
    with torch.no_grad():
        disp = net(left, right)[0, 0].numpy()
    depth = disparity_to_depth(disp, frame.focal, frame.baseline)
    png = read_png_unchanged(folder / f"{ids[1]}.png")
    assert png.shape == frame.shape and (png > 0).mean() > 0.9
    _agrees(png, depth)


def test_ssdc_writes_every_frame_as_the_networks_completion(dataset, weights, capsys):
    from scadc.inputs.ssdc import load_official_checkpoint, optimize_for_inference

    assert main(["depth", "--data", str(dataset.root), "--source", f"ssdc:checkpoint={weights['ssdc']},batch=3",
                 "--name", "ssdc-ref"]) == 0  # a batch of 3 frames, then one of 1
    assert "depth ssdc-ref: 4 written" in capsys.readouterr().out
    folder = dataset.root / "depth" / "ssdc-ref"
    ids = dataset_frames(dataset)
    assert sorted(p.stem for p in folder.glob("*.png")) == sorted(ids)
    record = json.loads((folder / "source.json").read_text())
    assert (record["kind"], record["mode"], record["layers"]) == ("ssdc", "rgbd", 34)

    net = optimize_for_inference(load_official_checkpoint(weights["ssdc"]))  # the form the source runs
    for fid in (ids[0], ids[3]):  # one of the 3-frame batch, the frame alone
        frame = load_frame(dataset, fid)
        rgb = torch.from_numpy(frame.rgb_left).permute(2, 0, 1)[None].float()
        with torch.no_grad():
            depth = net(rgb, torch.from_numpy(frame.sparse_depth)[None, None])[0, 0].numpy()
        png = read_png_unchanged(folder / f"{fid}.png")
        assert (png >= round(0.9 * 256)).all()  # dense, with the official 0.9 m floor
        _agrees(png, depth)


def test_sources_pickle_without_their_network(weights):
    """``--workers`` sends the source to worker processes, which load the network themselves."""
    source = build_source(f"ssdc:checkpoint={weights['ssdc']},device=cpu")
    clone = pickle.loads(pickle.dumps(source))
    assert clone._net is None and clone.config() == source.config() and clone.batch_size == 1
    assert clone.network() is not None


def test_a_wrong_checkpoint_is_one_line_naming_the_file_and_key_exit_2(dataset, weights, tmp_path, capsys):
    from scadc.inputs.psmnet import build_psmnet

    state = build_psmnet("basic").state_dict()
    del state["classify.2.weight"]
    bad = save_psmnet_checkpoint(tmp_path / "bad.tar", state)
    cases = [
        (f"psmnet:checkpoint={bad}", [str(bad), "missing key 'module.classify.2.weight'"]),
        (f"ssdc:checkpoint={weights['psmnet']}", [str(weights["psmnet"]), "no 'model' entry", "'state_dict'"]),
        (f"psmnet:checkpoint={weights['ssdc']}", [str(weights["ssdc"]), "no 'state_dict' entry"]),
        (f"psmnet:checkpoint={tmp_path / 'none.tar'}", ["none.tar", "not found"]),
        ("psmnet", ["psmnet:checkpoint=PATH"]),
        (f"ssdc:checkpoint={weights['ssdc']},batch=-1", ["batch=-1"]),
        (f"psmnet:checkpoint={weights['psmnet']},maxdisp=50", ["multiple of 4"]),
        (f"ssdc:checkpoint={weights['ssdc']},device=tpu", ["device='tpu'", "auto, cpu, cuda"]),
    ]
    if not torch.cuda.is_available():
        cases.append((f"ssdc:checkpoint={weights['ssdc']},device=cuda", ["device=cuda: torch sees no CUDA device"]))
    for spec, needles in cases:
        assert main(["depth", "--data", str(dataset.root), "--source", spec]) == 2, spec
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("depthseg depth: error: "), err
        for n in needles:
            assert n in err, err
    for folder in ("psmnet", "ssdc"):  # refused before any folder was made
        assert not (dataset.root / "depth" / folder).exists(), folder


def test_depth_generation_hands_a_batched_source_its_batches(dataset):
    """``write_depth_maps`` gives a source ``batch_size`` frames a call (the last batch shorter), and checks and
    writes each map as for a frame-by-frame source."""
    from depthseg.depth.generate import write_depth_maps
    from depthseg.depth.source import DepthSource

    class Batched(DepthSource):
        kind = "batched-test"
        calls: list[int] = []

        @classmethod
        def from_spec(cls, spec):
            return cls()

        @property
        def name(self):
            return "batched-test"

        @property
        def batch_size(self):
            return 3

        def compute(self, frame):
            raise AssertionError("a batched source is called through compute_batch")

        def compute_batch(self, frames):
            self.calls.append(len(frames))
            return [np.full(f.shape, 1.0 + i, np.float32) for i, f in enumerate(frames)]

    ids = dataset_frames(dataset)
    summary = write_depth_maps(dataset, Batched(), ids, progress=False)
    assert summary.written == 4 and Batched.calls == [3, 1]
    values = [int(read_png_unchanged(dataset.depth("batched-test", fid))[0, 0]) for fid in ids]
    assert values == [256, 512, 768, 256]  # each frame got its own map of its batch
