"""ONNX export (``depthseg export``) of the checkpoints real tiny ``train-seg`` and ``train-depth`` runs write:
dynamic batch and size, onnxruntime against PyTorch on the dataset's own inputs; the one-line errors for bad
checkpoints, a checkpoint of another model and an existing output."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch

from depthseg.cli import main
from depthseg.segmentation.checkpoint import load_segmenter
from tests.seg_fixtures import make_tiny_layout
from tests.test_seg_tasks import _TINY, REPO

HAVE_ONNX = all(importlib.util.find_spec(m) for m in ("onnx", "onnxscript"))
HAVE_ORT = importlib.util.find_spec("onnxruntime") is not None
pytestmark = pytest.mark.skipif(not HAVE_ONNX, reason="onnx/onnxscript not installed")

#: run name -> (config, overrides): AdapNet++ on RGB, AdapNet++ on one-channel depth, the SSMA of both
RUNS = {
    "rgb": ("adapnet_rgb_synth.yaml", []),
    "depth": ("adapnet_depth_synth.yaml", ["depth.name=depth", "depth.fill=none"]),
    "ssma": ("ssma_synth.yaml", ["depth.name=depth", "depth.fill=none", "fusion.experts=finetune"]),
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """``(tmp, data, run name -> best.pt)`` of three three-step ``depthseg train-seg`` runs on the tiny layout."""
    torch.set_num_threads(1)
    tmp = tmp_path_factory.mktemp("export")
    data = make_tiny_layout(tmp / "data", n_train=2, n_val=2)
    done: dict[str, Path] = {}
    for name, (config, extra) in RUNS.items():
        experts = [f"fusion.rgb_checkpoint={done['rgb']}", f"fusion.depth_checkpoint={done['depth']}"] \
            if name == "ssma" else []
        assert main(["train-seg", "--config", str(REPO / "configs" / config), *_TINY, "train.steps=3",
                     "train.val_every=3", "train.lr=0.01", f"data.root={data}", f"train.output_dir={tmp / name}",
                     *extra, *experts]) == 0
        done[name] = tmp / name / "checkpoints" / "best.pt"
    return tmp, data, done


@pytest.mark.slow
@pytest.mark.parametrize("run, model, inputs", [("rgb", "adapnet", {"rgb": 3}), ("depth", "adapnet", {"depth": 1}),
                                                ("ssma", "ssma", {"rgb": 3, "depth": 1})])
def test_export_of_a_train_seg_checkpoint_matches_pytorch(runs, capsys, run: str, model: str,
                                                          inputs: dict[str, int]) -> None:
    tmp, data, ckpts = runs
    out = tmp / f"{run}.onnx"
    assert main(["export", model, "--checkpoint", str(ckpts[run]), "--out", str(out), "--size", "48x32"]) == 0  # WxH
    printed = capsys.readouterr().out
    names = ", ".join(f"{k} [B,{c},H,W]" for k, c in inputs.items())
    assert out.is_file() and f"inputs {names})" in printed, printed
    if not HAVE_ORT:
        assert "not checked" in printed
        return
    first = next(iter(inputs.values()))
    assert "onnxruntime matches PyTorch" in printed and f"at inputs 2x{first}x32x48 and 1x{first}x37x51" in printed
    import onnxruntime as ort

    # the exported graph on a real batch of the dataset (its normalised image, its encoded depth; 48x96, batch 2)
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == list(inputs)
    segmenter = load_segmenter(ckpts[run])
    dataset = segmenter.dataset(data, "val")
    batch = {k: torch.stack([dataset[i][k] for i in range(2)]) for k in inputs}
    got = session.run(["out"], {k: batch[k].numpy() for k in inputs})[0]
    with torch.no_grad():
        expected = segmenter(batch)
    assert got.shape == (2, 19, 48, 96) and expected.abs().max() > 0.1
    torch.testing.assert_close(torch.from_numpy(got), expected, rtol=1e-4, atol=1e-4 * float(expected.abs().max()))
    assert (np.argmax(got, 1) == expected.argmax(1).numpy()).mean() > 0.999

    # an existing output is not replaced without --overwrite, and says so before loading the model
    assert main(["export", model, "--checkpoint", str(ckpts[run]), "--out", str(out)]) == 2
    assert "exists (use --overwrite" in capsys.readouterr().err


def test_a_checkpoint_of_another_model_is_refused_in_one_line(runs, capsys) -> None:
    tmp, _, ckpts = runs
    assert main(["export", "adapnet", "--checkpoint", str(ckpts["rgb"]), "--out", str(tmp / "x.onnx"), "--size",
                 "104x32"]) == 2  # torch.export cannot trace the padding to multiples of 16 at another size
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--size 104x32: the AdapNet++ is traced at a height and width that are " \
                                     "multiples of 16, e.g. 112x32" in err
    assert main(["export", "ssma", "--checkpoint", str(ckpts["rgb"]), "--out", str(tmp / "x.onnx")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{ckpts['rgb']}: its model.arch is adapnet_pp (AdapNet++), not ssma" in err
    assert "export it as `depthseg export adapnet`" in err
    assert main(["export", "scadc", "--checkpoint", str(ckpts["ssma"]), "--out", str(tmp / "x.onnx")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a depthseg train-depth checkpoint" in err
    assert not (tmp / "x.onnx").exists()


def test_cli_errors_are_one_line(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    for model in ("adapnet", "ssma", "scadc"):
        assert main(["export", model, "--checkpoint", str(bad), "--out", str(tmp_path / "m.onnx")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"{bad}: not a depthseg checkpoint" in err, err
    torch.save({"version": 1, "model": {}, "config": {"model": {"colour": 1}}}, bad)  # not train-seg's
    assert main(["export", "adapnet", "--checkpoint", str(bad), "--out", str(tmp_path / "m.onnx")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{bad}: not a segmentation checkpoint" in err
    assert main(["export", "adapnet", "--checkpoint", str(bad), "--out", "m.onnx", "--size", "big"]) == 2
    assert "expected WIDTHxHEIGHT" in capsys.readouterr().err
    assert not (tmp_path / "m.onnx").exists()


@pytest.mark.slow
def test_export_of_a_train_depth_checkpoint(tmp_path: Path, capsys) -> None:
    from tests.test_scadc_completion import make_dataset

    torch.set_num_threads(1)
    make_dataset(tmp_path / "data")
    assert main(["train-depth", "--config", str(REPO / "configs" / "scadc_synth.yaml"),
                 f"data.root={tmp_path / 'data'}", f"train.output_dir={tmp_path / 'run'}", "train.steps=1",
                 "train.batch_size=2", "train.progress=false", "train.val_every=0", "data.resize=[32, 48]",
                 "data.crop=[32, 48]", "model.width=4", "model.apc_width=4"]) == 0
    capsys.readouterr()
    out = tmp_path / "scadc.onnx"
    assert main(["export", "scadc", "--checkpoint", str(tmp_path / "run" / "checkpoints" / "last.pt"), "--out",
                 str(out), "--size", "48x32"]) == 0
    printed = capsys.readouterr().out
    assert out.is_file() and "SCADC (inference form), step 1" in printed
    assert "inputs stereo [B,1,H,W], lidar [B,1,H,W], sparse [B,1,H,W])" in printed
    assert "onnxruntime matches PyTorch" in printed or not HAVE_ORT
