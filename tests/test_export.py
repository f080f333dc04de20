"""ONNX export (``depthseg export``): a training checkpoint -> ONNX with dynamic batch and size, checked with
onnxruntime; and the one-line errors for bad checkpoints and outputs."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch

import ssma
from depthseg import export
from depthseg.cli import main
from depthseg.errors import DepthsegError
from tests.ssma_helpers import randomise_batchnorm

HAVE_ONNX = all(importlib.util.find_spec(m) for m in ("onnx", "onnxscript"))
HAVE_ORT = importlib.util.find_spec("onnxruntime") is not None
TINY = {"num_classes": 3, "backbone": "resnet18", "width": 0.125}


def _checkpoint(path: Path, kind: str, model_args: dict, model: torch.nn.Module | None = None) -> Path:
    torch.manual_seed(0)
    if model is None:
        model = (ssma.ssma if kind == "ssma" else ssma.adapnet_pp)(**model_args)
    randomise_batchnorm(model)
    torch.save({"version": 1, "step": 3, "model": model.state_dict(), "config": {"model": model_args}}, path)
    return path


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_ONNX, reason="onnx/onnxscript not installed")
def test_export_ssma_with_dynamic_sizes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    torch.set_num_threads(1)
    args = {**TINY, "depth_channels": 1}
    ckpt = _checkpoint(tmp_path / "ssma.pt", "ssma", args)
    out = tmp_path / "ssma.onnx"
    assert main(["export", "ssma", "--checkpoint", str(ckpt), "--out", str(out), "--size", "48x32"]) == 0  # WxH
    printed = capsys.readouterr().out
    assert out.is_file() and "SSMA" in printed
    if not HAVE_ORT:
        assert "not checked" in printed
        return
    assert "onnxruntime matches PyTorch" in printed and "1x3x37x51" in printed
    import onnxruntime as ort

    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["rgb", "depth"]
    rgb, depth = torch.randn(3, 3, 21, 70), torch.randn(3, 1, 21, 70)
    got = session.run(["out"], {"rgb": rgb.numpy(), "depth": depth.numpy()})[0]
    model = ssma.ssma(**args).eval()
    model.load_state_dict(torch.load(ckpt, weights_only=True)["model"])
    with torch.no_grad():
        expected = model(rgb, depth)["out"]
    assert got.shape == (3, 3, 21, 70) and expected.abs().max() > 0.1
    torch.testing.assert_close(torch.from_numpy(got), expected, rtol=1e-4, atol=1e-5)

    # an existing output is not replaced without --overwrite
    assert main(["export", "ssma", "--checkpoint", str(ckpt), "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err


def test_builder_hook_and_config_errors(tmp_path: Path) -> None:
    ckpt = _checkpoint(tmp_path / "a.pt", "adapnet", TINY)
    state = torch.load(ckpt, weights_only=True)
    # a builder hook (how depthseg.segmentation builds a model from its own config) replaces the default one
    seen = []

    def build(config):
        seen.append(config)
        return ssma.adapnet_pp(**config["model"])

    spec = export.EXPORTS["adapnet"](state, build)
    assert seen == [state["config"]] and spec.input_names == ("image",) and spec.input_channels == (3,)
    with torch.no_grad():
        assert spec.module(torch.randn(1, 3, 20, 30)).shape == (1, 3, 20, 30)

    with pytest.raises(DepthsegError, match="no 'model' section"):
        export.EXPORTS["adapnet"]({"model": state["model"], "config": {}})
    with pytest.raises(DepthsegError, match="does not take: colour"):
        export.EXPORTS["adapnet"]({"model": state["model"], "config": {"model": {**TINY, "colour": 1}}})
    with pytest.raises(DepthsegError, match="do not fit"):
        export.EXPORTS["adapnet"]({"model": state["model"], "config": {"model": {**TINY, "num_classes": 4}}})
    with pytest.raises(DepthsegError, match="do not fit"):
        export.EXPORTS["ssma"]({"model": state["model"], "config": {"model": TINY}})


def test_cli_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["export", "adapnet", "--checkpoint", str(bad), "--out", str(tmp_path / "m.onnx")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a depthseg checkpoint" in err
    ckpt = _checkpoint(tmp_path / "a.pt", "adapnet", {**TINY, "num_classes": 2})
    torch.save({**torch.load(ckpt, weights_only=True), "config": {}}, ckpt)
    assert main(["export", "adapnet", "--checkpoint", str(ckpt), "--out", str(tmp_path / "m.onnx")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(ckpt) in err and "'model' section" in err
    assert main(["export", "adapnet", "--checkpoint", str(ckpt), "--out", "m.onnx", "--size", "big"]) == 2
    assert not (tmp_path / "m.onnx").exists()
