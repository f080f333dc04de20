"""PSMNet (scadc.inputs.psmnet): parity with the official code's outputs, padding, the released-checkpoint
converter and its errors, the inference form."""

from __future__ import annotations

import pytest
import torch

from scadc.inputs.psmnet import (
    build_psmnet,
    load_official_checkpoint,
    normalize,
    optimize_for_inference,
    padding,
    resize_linear,
)

from .input_network_fixtures import (
    PSMNET_REFS,
    assert_one_line_checkpoint_error,
    need,
    psmnet_checkpoint,
    save_psmnet_checkpoint,
)

CASE = "kitti46_crop256x320"


def _rel(out: torch.Tensor, ref: torch.Tensor) -> float:
    return float((out.reshape(ref.shape) - ref).abs().max() / ref.abs().max())


@pytest.fixture(scope="module")
def refs():
    root = need(PSMNET_REFS, "psmnet")
    return root, torch.load(root / "inputs.pt", weights_only=True)


@pytest.mark.parametrize("variant,align", [("stackhourglass", True), ("stackhourglass", False), ("basic", True),
                                           ("basic", False)])
def test_parity_with_the_official_outputs(refs, variant, align):
    root, inputs = refs
    files = {"stackhourglass": ("state_dict.pt", "outputs.pt"), "basic": ("state_dict_basic.pt", "outputs_basic.pt")}
    sd_file, out_file = files[variant]
    net = load_official_checkpoint(root / sd_file, align_corners=align)
    assert net.variant == variant and not net.training
    case = inputs[CASE]
    ref = torch.load(root / out_file, weights_only=True)[f"align_corners_{align}"][CASE]["disp"]
    with torch.no_grad():
        out = net(case["left"], case["right"])
    assert out.shape == ref.shape == (1, 1, 256, 320)
    assert _rel(out, ref) <= 1e-4, _rel(out, ref)
    assert float((out - ref).abs().mean()) < 5e-4  # the README's suggestion, in pixels
    if variant == "stackhourglass" and align:  # the features too (the SPP's bilinear upsampling)
        with torch.no_grad():
            left = net.feature_extraction(case["left"])
        full = torch.load(root / out_file, weights_only=True)["align_corners_True"][CASE]
        assert _rel(left, full["feature_left"]) <= 1e-4


@pytest.mark.slow
def test_full_frame_is_padded_as_submission_py_and_cropped_back(refs):
    """The unpadded 1242x375 pair in, the reference (computed on submission.py's padded 1248x384) cropped out."""
    root, inputs = refs
    case = inputs["kitti46_full_padded"]
    top, right = case["top_pad"], case["right_pad"]
    assert padding(375, 1242) == (top, right) == (9, 6)
    left, right_img = (case[k][..., top:, : 1248 - right] for k in ("left", "right"))
    ref = torch.load(root / "outputs.pt", weights_only=True)["align_corners_True"]["kitti46_full_padded"]["disp"]
    net = load_official_checkpoint(root / "state_dict.pt")
    with torch.no_grad():
        out = net(left, right_img)
    assert out.shape == (1, 1, 375, 1242)
    assert _rel(out, ref[..., top:, :-right]) <= 1e-4


def test_normalize_is_the_official_transform(refs, samples):
    from depthseg.io.images import read_rgb

    _, inputs = refs
    rgb = torch.from_numpy(read_rgb(samples / "stereo2015/training/image_2/000046_10.png")).permute(2, 0, 1)[None]
    x = normalize(rgb)[..., 119:375, 400:720]
    assert torch.allclose(x, inputs[CASE]["left"], atol=1e-6, rtol=0)


def test_padding_reaches_a_multiple_of_16_and_at_least_256():
    assert padding(256, 320) == (0, 0)
    assert padding(375, 1242) == (9, 6)
    assert padding(96, 320) == (160, 0)  # the SPP's 64x64 pool needs 256 rows
    assert padding(125, 414) == (131, 2)


def test_any_size_gives_the_disparity_at_the_input_size():
    torch.manual_seed(0)
    net = build_psmnet("basic", maxdisp=16).eval()
    left, right = torch.randn(1, 3, 40, 70), torch.randn(1, 3, 40, 70)
    top, right_pad = padding(40, 70)
    with torch.no_grad():
        out = net(left, right)
        padded = net(*(torch.nn.functional.pad(v, (0, right_pad, top, 0)) for v in (left, right)))
    assert out.shape == (1, 1, 40, 70) and padded.shape == (1, 1, 256, 256) and torch.isfinite(out).all()
    assert 0 <= float(out.min()) and float(out.max()) <= 15
    assert torch.equal(out, padded[..., top:, :70])  # the crop of the padded pair's output


@pytest.mark.parametrize("align", [True, False])
@pytest.mark.parametrize("shape, size", [((2, 1, 48, 16, 20), (192, 64, 80)), ((1, 2, 1, 3), (5, 9)),
                                         ((1, 2, 9, 13), (4, 5)), ((1, 3, 4, 6), (1, 3))])
def test_the_exported_upsampling_is_interpolate(align, shape, size):
    """What torch.export traces instead of F.interpolate (onnxruntime's Resize rounds the coordinates otherwise):
    the same numbers, up and down, a single row included."""
    x = 10 * torch.randn(*shape, generator=torch.Generator().manual_seed(len(size)))
    mode = {2: "bilinear", 3: "trilinear"}[len(size)]
    ref = torch.nn.functional.interpolate(x, size=size, mode=mode, align_corners=align)
    assert _rel(resize_linear(x, size, align), ref) < 1e-6


def test_inference_form_is_a_new_module_with_the_same_outputs():
    torch.manual_seed(0)
    net = build_psmnet("stackhourglass", maxdisp=16).eval()
    with torch.no_grad():
        for m in net.modules():  # non-trivial BN statistics
            if isinstance(m, (torch.nn.BatchNorm2d, torch.nn.BatchNorm3d)):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 2.0)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    fast = optimize_for_inference(net)
    assert fast is not net and all(torch.equal(before[k], v) for k, v in net.state_dict().items())
    assert not any(isinstance(m, (torch.nn.BatchNorm2d, torch.nn.BatchNorm3d)) for m in fast.modules())
    assert any(isinstance(m, torch.nn.BatchNorm3d) for m in net.modules())
    x = torch.randn(1, 3, 64, 96)
    with torch.no_grad():
        a, b = net(x, x.roll(2, -1)), fast(x, x.roll(2, -1))
    assert _rel(b, a) < 1e-4
    with pytest.raises(RuntimeError, match="optimize_for_inference"):  # the copy is inference-only
        fast.train()
    net.train()


# ---- the converter: the released layout, and one-line errors naming the file and the key ----------------------

@pytest.fixture(scope="module")
def basic_state():
    torch.manual_seed(0)
    return build_psmnet("basic").state_dict()


@pytest.mark.parametrize("legacy", [False, True])
def test_loads_the_released_layout(tmp_path, basic_state, legacy):
    path = save_psmnet_checkpoint(tmp_path / "pretrained_model_KITTI2015.tar", basic_state, legacy=legacy)
    net = load_official_checkpoint(path)
    assert net.variant == "basic" and not net.training
    assert all(torch.equal(v, basic_state[k]) for k, v in net.state_dict().items())


def test_checkpoints_without_num_batches_tracked_load(tmp_path, basic_state):
    """Files saved by torch 0.4.0 have no ``num_batches_tracked``; eval mode never reads it."""
    state = {k: v for k, v in basic_state.items() if not k.endswith("num_batches_tracked")}
    load_official_checkpoint(save_psmnet_checkpoint(tmp_path / "old.tar", state))


def _one_line_error(path, *needles):
    return assert_one_line_checkpoint_error(load_official_checkpoint, path, *needles)


def test_missing_extra_and_misshaped_keys_are_named(tmp_path, basic_state):
    key = "feature_extraction.layer2.3.conv1.0.0.weight"
    missing = {k: v for k, v in basic_state.items() if k != key}
    _one_line_error(save_psmnet_checkpoint(tmp_path / "missing.tar", missing), "missing key", f"'module.{key}'")
    extra = {**basic_state, "dres9.0.0.weight": torch.zeros(1)}
    _one_line_error(save_psmnet_checkpoint(tmp_path / "extra.tar", extra), "unexpected key",
                    "'module.dres9.0.0.weight'")
    wrong = {**basic_state, key: torch.zeros(64, 64, 3, 1)}
    _one_line_error(save_psmnet_checkpoint(tmp_path / "shape.tar", wrong), f"'module.{key}'", "(64, 64, 3, 1)",
                    "(64, 64, 3, 3)")


def test_a_file_that_is_no_checkpoint_is_refused_in_one_line(tmp_path):
    text = tmp_path / "notes.tar"
    text.write_text("not a checkpoint\n")
    _one_line_error(text, "not a PyTorch checkpoint")
    other = tmp_path / "other.tar"
    torch.save({"model": {}}, other)
    _one_line_error(other, "no 'state_dict' entry", "'model'")
    _one_line_error(tmp_path / "absent.tar", "not found")


def test_a_file_with_arbitrary_objects_is_not_unpickled(tmp_path, basic_state):
    path = tmp_path / "pickled.tar"
    torch.save({"state_dict": basic_state, "opener": open}, path)  # a callable: weights_only refuses it
    _one_line_error(path, "weights-only")


def test_a_stereo_checkpoint_of_the_shared_files_converts(tmp_path):
    """The default fixture (shared weights when present) round-trips through the released layout."""
    net = load_official_checkpoint(psmnet_checkpoint(tmp_path / "x.tar"))
    assert net.variant == "stackhourglass" and sum(p.numel() for p in net.parameters()) == 5_224_768
