"""ONNX export of SCADC's input networks from their released checkpoint files (``depthseg export psmnet|ssdc``):
files in the layouts the official training scripts write (and, with ../shared, the official reference weights
themselves), the exported graph against PyTorch in onnxruntime at sizes other than the traced one (and against the
official code's outputs), and the one-line errors of wrong files."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch

from depthseg.cli import main
from depthseg.depth.network_export import psmnet_example, ssdc_example
from scadc.inputs import psmnet, ssdc

from .input_network_fixtures import (
    PSMNET_REFS,
    SSDC_REFS,
    need,
    psmnet_checkpoint,
    save_psmnet_checkpoint,
    ssdc_checkpoint,
)

HAVE_ONNX = all(importlib.util.find_spec(m) for m in ("onnx", "onnxscript"))
HAVE_ORT = importlib.util.find_spec("onnxruntime") is not None
pytestmark = pytest.mark.skipif(not HAVE_ONNX, reason="onnx/onnxscript not installed")


def _export(capsys, model: str, checkpoint: Path, out: Path, size: str = "48x32", *options: str) -> str:
    assert main(["export", model, "--checkpoint", str(checkpoint), "--out", str(out), "--size", size, *options]) == 0
    printed = capsys.readouterr().out
    assert out.is_file(), printed
    return printed


def _session(path: Path, inputs: list[str], outputs: list[str]):
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == inputs and [o.name for o in session.get_outputs()] == outputs
    dims = [list(i.shape) for i in session.get_inputs()]  # batch, H and W symbolic (named), channels fixed
    assert all(isinstance(d[0], str) and isinstance(d[2], str) and isinstance(d[3], str) for d in dims), dims
    return session


def _run(session, names: tuple[str, ...], tensors: tuple[torch.Tensor, ...]) -> torch.Tensor:
    return torch.from_numpy(session.run(None, {n: t.numpy() for n, t in zip(names, tensors)})[0])


def _rel(got: torch.Tensor, ref: torch.Tensor) -> float:
    return float((got - ref).abs().max() / ref.abs().max())


# ---- SSDC ----------------------------------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("mode", ["rgbd", "gd"])
def test_ssdc_export_of_a_main_py_checkpoint_matches_pytorch(tmp_path: Path, capsys, mode: str) -> None:
    torch.set_num_threads(1)
    ckpt = ssdc_checkpoint(tmp_path / "model_best.pth.tar", mode)  # main.py's layout
    out = tmp_path / "ssdc.onnx"
    printed = _export(capsys, "ssdc", ckpt, out)
    assert f"(SSDC {mode} ResNet-34 (inference form), 26." in printed
    assert "inputs rgb [B,3,H,W], sparse [B,1,H,W])" in printed
    if not HAVE_ORT:
        assert "not checked" in printed
        return
    assert "onnxruntime matches PyTorch" in printed and "at inputs 2x3x32x48 and 1x3x37x51" in printed
    session = _session(out, ["rgb", "sparse"], ["depth"])
    net = ssdc.load_official_checkpoint(ckpt)  # the network as built, not the exported BN-folded form
    for batch, h, w in ((3, 40, 100), (1, 64, 208)):  # neither the traced size nor the check's
        x = ssdc_example(batch, h, w, torch.Generator().manual_seed(h))
        with torch.no_grad():
            expected = net(*x)
        got = _run(session, ("rgb", "sparse"), x)
        assert got.shape == (batch, 1, h, w) and expected.amax() > 2 * ssdc.MIN_DEPTH
        assert _rel(got, expected) <= 1e-4, _rel(got, expected)


@pytest.mark.slow
def test_ssdc_export_of_the_official_weights_reproduces_the_official_outputs(tmp_path: Path, capsys) -> None:
    refs = need(SSDC_REFS, "ssdc")
    torch.set_num_threads(1)
    out = tmp_path / "ssdc.onnx"
    printed = _export(capsys, "ssdc", refs / "state_dict.pt", out)  # {'model': ...}: the release's layout
    assert "(SSDC rgbd ResNet-34" in printed
    if not HAVE_ORT:
        pytest.skip("onnxruntime not installed")
    case = "raw_style_crop64x208"
    x = torch.load(refs / "inputs.pt", weights_only=True)[case]
    ref = torch.load(refs / "outputs.pt", weights_only=True)[case]["pred"]
    got = _run(_session(out, ["rgb", "sparse"], ["depth"]), ("rgb", "sparse"), (x["rgb_uint8"].float(), x["d"]))
    assert got.shape == ref.shape == (1, 1, 64, 208)
    assert _rel(got, ref) <= 1e-4, _rel(got, ref)


# ---- PSMNet --------------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_psmnet_export_of_a_finetune_py_checkpoint_matches_pytorch(tmp_path: Path, capsys) -> None:
    """Traced at 48x32 (padded to 256x256 inside) with the SceneFlow model's options (``--maxdisp 96
    --align-corners 0``, which reach the network); the graph runs at a size whose SPP pools give 1 row and 2 columns,
    beyond 256 (padded to 272x528), and at a multiple of 16 that needs no padding. The defaults (192, align_corners
    True) are exported from the official weights below."""
    torch.set_num_threads(1)
    ckpt = psmnet_checkpoint(tmp_path / "pretrained_model_KITTI2015.tar")  # finetune.py's layout, 'module.' keys
    out = tmp_path / "psmnet.onnx"
    printed = _export(capsys, "psmnet", ckpt, out, "48x32", "--maxdisp", "96", "--align-corners", "0")
    assert "(PSMNet stackhourglass (inference form), maxdisp 96, align_corners False, 5.22 M parameters" in printed
    assert "inputs left [B,3,H,W], right [B,3,H,W])" in printed
    if not HAVE_ORT:
        assert "not checked" in printed
        return
    assert "onnxruntime matches PyTorch" in printed and "at inputs 2x3x32x48 and 1x3x37x51" in printed
    session = _session(out, ["left", "right"], ["disparity"])
    net = psmnet.load_official_checkpoint(ckpt, maxdisp=96, align_corners=False)  # as built, not BN-folded
    for batch, h, w in ((1, 260, 520), (2, 256, 256)):
        x = psmnet_example(batch, h, w, torch.Generator().manual_seed(h))
        with torch.no_grad():
            expected = net(*x)
        got = _run(session, ("left", "right"), x)
        assert got.shape == (batch, 1, h, w) and expected.amax() > 1
        assert _rel(got, expected) <= 1e-4, _rel(got, expected)


def test_psmnet_options_are_refused_for_other_models_and_checked(tmp_path: Path, capsys) -> None:
    ckpt = psmnet_checkpoint(tmp_path / "pretrained_model_KITTI2015.tar")
    out = tmp_path / "x.onnx"
    assert main(["export", "ssdc", "--checkpoint", str(ckpt), "--out", str(out), "--maxdisp", "96"]) == 2
    assert "depthseg export ssdc: --maxdisp apply to psmnet only" in capsys.readouterr().err
    assert main(["export", "psmnet", "--checkpoint", str(ckpt), "--out", str(out), "--maxdisp", "90"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "psmnet: maxdisp must be a positive multiple of 4, got 90" in err
    assert not out.exists()


@pytest.mark.slow
def test_psmnet_export_of_the_official_weights_reproduces_the_official_outputs(tmp_path: Path, capsys) -> None:
    refs = need(PSMNET_REFS, "psmnet")
    torch.set_num_threads(1)
    out = tmp_path / "psmnet.onnx"
    printed = _export(capsys, "psmnet", refs / "state_dict.pt", out)  # {'state_dict': 'module.' keys}, as released
    assert "(PSMNet stackhourglass" in printed
    if not HAVE_ORT:
        pytest.skip("onnxruntime not installed")
    case = "kitti46_crop256x320"
    x = torch.load(refs / "inputs.pt", weights_only=True)[case]
    ref = torch.load(refs / "outputs.pt", weights_only=True)["align_corners_True"][case]["disp"]
    got = _run(_session(out, ["left", "right"], ["disparity"]), ("left", "right"), (x["left"], x["right"]))
    assert got.shape == ref.shape == (1, 1, 256, 320)
    assert _rel(got, ref) <= 1e-4, _rel(got, ref)


# ---- wrong files ---------------------------------------------------------------------------------------------

def _refused(capsys, model: str, checkpoint: Path, out: Path, *parts: str) -> None:
    assert main(["export", model, "--checkpoint", str(checkpoint), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(checkpoint) in err, err
    for part in parts:
        assert part in err, err
    assert not out.exists()


def test_wrong_files_are_refused_in_one_line(tmp_path: Path, capsys) -> None:
    out = tmp_path / "m.onnx"
    text = tmp_path / "notes.txt"
    text.write_text("not a checkpoint\n")
    for model in ("psmnet", "ssdc"):
        _refused(capsys, model, text, out, "not a PyTorch checkpoint")
        _refused(capsys, model, tmp_path / "absent.tar", out, f"{model} checkpoint file not found")
    torch.manual_seed(0)
    state = psmnet.build_psmnet("basic", maxdisp=16).state_dict()
    released = save_psmnet_checkpoint(tmp_path / "psmnet_basic.tar", state)
    _refused(capsys, "ssdc", released, out, "no 'model' entry", "'state_dict'")  # a PSMNet file is no SSDC one
    del state["classify.2.weight"]
    _refused(capsys, "psmnet", save_psmnet_checkpoint(tmp_path / "missing.tar", state), out,
             "missing key 'module.classify.2.weight'")
    torch.save({"epoch": 1, "model": ssdc.DepthCompletionNet("gd", 18).state_dict()}, tmp_path / "ssdc.pth.tar")
    _refused(capsys, "psmnet", tmp_path / "ssdc.pth.tar", out, "no 'state_dict' entry")  # and an SSDC one no PSMNet
