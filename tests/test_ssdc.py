"""SSDC (scadc.inputs.ssdc): parity with the official code's outputs, both input modes, the checkpoint main.py
writes and the converter's errors, the inference form."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import torch

from scadc.inputs.ssdc import DepthCompletionNet, grey, load_official_checkpoint, optimize_for_inference

from .input_network_fixtures import (
    SSDC_REFS,
    assert_one_line_checkpoint_error,
    need,
    save_ssdc_checkpoint,
    ssdc_checkpoint,
)


def _rel(out: torch.Tensor, ref: torch.Tensor) -> float:
    return float((out.reshape(ref.shape) - ref).abs().max() / ref.abs().max())


@pytest.fixture(scope="module")
def refs():
    root = need(SSDC_REFS, "ssdc")
    return (root, torch.load(root / "inputs.pt", weights_only=True), torch.load(root / "outputs.pt",
                                                                                weights_only=True))


@pytest.mark.parametrize("case", ["raw_style_crop64x208", pytest.param("raw_style_352x1216",
                                                                       marks=pytest.mark.slow)])
def test_parity_with_the_official_outputs(refs, case):
    root, inputs, outputs = refs
    net = load_official_checkpoint(root / "state_dict.pt")  # {'model': float16 tensors}, as the README says
    assert (net.mode, net.layers) == ("rgbd", 34) and not net.training
    assert sum(p.numel() for p in net.parameters()) == 26_108_193
    x = inputs[case]
    with torch.no_grad():
        out = net(x["rgb_uint8"].float(), x["d"])
    ref = outputs[case]["pred"]
    assert out.shape == ref.shape
    assert _rel(out, ref) <= 1e-4 and float((out - ref).abs().max()) < 1e-4  # metres
    fast = optimize_for_inference(net)
    with torch.no_grad():
        assert _rel(fast(x["rgb_uint8"].float(), x["d"]), ref) <= 1e-4


def test_grey_is_pils_convert_L():
    from PIL import Image

    rgb = torch.randint(0, 256, (1, 3, 17, 23), generator=torch.Generator().manual_seed(0), dtype=torch.uint8)
    rgb[0, :, 0, :3] = torch.tensor([[0, 255, 128], [0, 255, 128], [0, 255, 127]], dtype=torch.uint8)
    pil = np.array(Image.fromarray(rgb[0].permute(1, 2, 0).numpy()).convert("L"))
    assert torch.equal(grey(rgb.float())[0, 0], torch.from_numpy(pil).float())


@pytest.fixture(scope="module")
def gd_state():
    torch.manual_seed(0)
    return DepthCompletionNet("gd", 18).state_dict()


def test_the_gd_release_is_told_by_its_first_layer_and_reads_grey(tmp_path, gd_state):
    """main.py's whole checkpoint (Namespace, metrics.Result, Adam state) loads with weights_only and without the
    official ``metrics`` module; the gd network reads the grey image (PIL's, see above) of the RGB it is given."""
    path = save_ssdc_checkpoint(tmp_path / "model_best.pth.tar", gd_state, "gd", layers=18)
    assert "metrics" not in sys.modules
    net = load_official_checkpoint(path)
    assert (net.mode, net.layers) == ("gd", 18)
    assert tuple(net.conv1_img[0].weight.shape) == (32, 1, 3, 3) and tuple(net.conv1_d[0].weight.shape) == (32, 1, 3, 3)
    g = torch.Generator().manual_seed(1)
    rgb = torch.randint(0, 256, (2, 3, 40, 56), generator=g).float()
    sparse = torch.where(torch.rand(2, 1, 40, 56, generator=g) < 0.1, 50 * torch.rand(2, 1, 40, 56, generator=g),
                         torch.zeros(()))
    grey_rgb = grey(rgb).expand(-1, 3, -1, -1)  # an image whose colours are its grey: the same grey
    with torch.no_grad():
        out = net(rgb, sparse)
        assert torch.equal(out, net(grey_rgb, sparse))  # the gd network sees the grey image only
        assert not torch.equal(out, net(rgb.flip(1), sparse))
    assert out.shape == (2, 1, 40, 56) and float(out.min()) >= 0.9 - 1e-6


def test_any_size_is_padded_to_16_and_cropped_back(gd_state):
    net = DepthCompletionNet("gd", 18).eval()
    net.load_state_dict(gd_state)
    g = torch.Generator().manual_seed(2)
    rgb, sparse = 255 * torch.rand(1, 3, 37, 61, generator=g), 30 * torch.rand(1, 1, 37, 61, generator=g)
    with torch.no_grad():
        out = net(rgb, sparse)
        padded = net(*(torch.nn.functional.pad(v, (0, 3, 11, 0)) for v in (rgb, sparse)))
    assert out.shape == (1, 1, 37, 61) and torch.equal(out, padded[..., 11:, :61])


def test_inference_form_is_a_new_module_with_the_same_outputs(gd_state):
    net = DepthCompletionNet("gd", 18).eval()
    net.load_state_dict(gd_state)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 2.0)
        net.convtf[0].weight.mul_(1e3)  # away from the 0.9 m floor
    before = {k: v.clone() for k, v in net.state_dict().items()}
    fast = optimize_for_inference(net)
    assert fast is not net and all(torch.equal(before[k], v) for k, v in net.state_dict().items())
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fast.modules())
    rgb, sparse = 255 * torch.rand(1, 3, 32, 48), 30 * torch.rand(1, 1, 32, 48)
    with torch.no_grad():
        a, b = net(rgb, sparse), fast(rgb, sparse)
    assert float(a.std()) > 0 and _rel(b, a) < 1e-4
    with pytest.raises(RuntimeError, match="optimize_for_inference"):  # the copy is inference-only
        fast.train()
    net.train()


# ---- one-line errors naming the file and the key ---------------------------------------------------------------

def _one_line_error(path, *needles):
    return assert_one_line_checkpoint_error(load_official_checkpoint, path, *needles)


def test_missing_extra_and_misshaped_keys_are_named(tmp_path, gd_state):
    key = "conv4.1.bn2.running_var"
    missing = {k: v for k, v in gd_state.items() if k != key}
    _one_line_error(save_ssdc_checkpoint(tmp_path / "missing.pth.tar", missing, "gd", 18), "missing key", f"'{key}'")
    extra = {**gd_state, "conv7.0.weight": torch.zeros(1)}
    _one_line_error(save_ssdc_checkpoint(tmp_path / "extra.pth.tar", extra, "gd", 18), "unexpected key",
                    "'conv7.0.weight'")
    wrong = {**gd_state, "convtf.0.bias": torch.zeros(2)}
    _one_line_error(save_ssdc_checkpoint(tmp_path / "shape.pth.tar", wrong, "gd", 18), "'convtf.0.bias'", "(2,)",
                    "(1,)")
    first = {**gd_state, "conv1_img.0.weight": torch.zeros(32, 2, 3, 3)}
    _one_line_error(save_ssdc_checkpoint(tmp_path / "first.pth.tar", first, "gd", 18), "'conv1_img.0.weight'",
                    "2 input channels")


def test_a_file_that_is_no_ssdc_checkpoint_is_refused_in_one_line(tmp_path):
    text = tmp_path / "model_best.pth.tar"
    text.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(100))
    _one_line_error(text, "not a PyTorch checkpoint")
    psm = tmp_path / "psmnet.tar"
    torch.save({"state_dict": {"module.x": torch.zeros(1)}}, psm)
    _one_line_error(psm, "no 'model' entry", "'state_dict'")


def test_the_shared_weights_round_trip_through_main_py_layout(tmp_path):
    net = load_official_checkpoint(ssdc_checkpoint(tmp_path / "model_best.pth.tar"))
    assert (net.mode, net.layers) == ("rgbd", 34)
