"""AdapNet++ and SSMA: parameter counts, tiny forward/backward for every body, odd sizes, inference rewrite,
expert loading and freezing, first-conv adaptation and ImageNet weight loading (no download)."""

from __future__ import annotations

import urllib.error

import pytest
import torch
import torchvision
from torch import nn

import ssma
from ssma import backbone
from ssma.backbone import MultiscaleConv2d, adapt_first_conv, build_body
from tests.ssma_helpers import randomise_batchnorm


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_parameter_counts_match_the_release_within_3_percent() -> None:
    with torch.device("meta"):
        adapnet = ssma.adapnet_pp(num_classes=19)
        fused = ssma.ssma(num_classes=19)
    assert abs(ssma.count_parameters(adapnet) / 30.2e6 - 1) < 0.03
    assert abs(ssma.count_parameters(fused) / 56.4e6 - 1) < 0.03
    # the fusion reuses AdapNet++'s encoder class for both experts
    assert type(fused.rgb_encoder) is type(adapnet.encoder) is type(fused.depth_encoder)


@pytest.mark.parametrize("name", ["resnet18", "resnet34", "resnet50"])
def test_adapnet_forward_backward_every_body(name: str) -> None:
    torch.manual_seed(0)
    model = ssma.adapnet_pp(num_classes=5, backbone=name, width=0.25).train()
    x = torch.randn(2, 3, 64, 64)
    out = model(x)
    assert set(out) == {"out", "aux_4", "aux_8"}
    for v in out.values():
        assert v.shape == (2, 5, 64, 64) and torch.isfinite(v).all()
    (out["out"].mean() + 0.6 * out["aux_4"].mean() + 0.5 * out["aux_8"].mean()).backward()
    grad = model.encoder.body.conv1.weight.grad
    assert grad is not None and grad.abs().sum() > 0
    model.eval()
    with torch.no_grad():
        assert set(model(x)) == {"out"}


def test_ssma_forward_backward_with_one_channel_depth() -> None:
    torch.manual_seed(0)
    model = ssma.ssma(num_classes=4, backbone="resnet18", depth_channels=1, width=0.25).train()
    out = model(torch.randn(2, 3, 48, 64), torch.randn(2, 1, 48, 64))
    assert {k: tuple(v.shape) for k, v in out.items()} == {k: (2, 4, 48, 64) for k in ("out", "aux_4", "aux_8")}
    out["out"].square().mean().backward()
    for part in (model.rgb_encoder, model.depth_encoder, model.fusion, model.decoder):
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in part.parameters())
    with pytest.raises(ValueError, match="differ"):
        model(torch.randn(1, 3, 48, 64), torch.randn(1, 1, 32, 64))


def test_odd_input_sizes_are_padded_and_cropped_back() -> None:
    torch.manual_seed(0)
    model = ssma.adapnet_pp(num_classes=3, backbone="resnet18", width=0.25).eval()
    randomise_batchnorm(model)
    x = torch.randn(1, 3, 37, 53)
    with torch.no_grad():
        out = model(x)["out"]
        padded = model(nn.functional.pad(x, (0, 11, 0, 11)))["out"]  # 48 x 64: a multiple of 16
    assert out.shape == (1, 3, 37, 53)
    torch.testing.assert_close(out, padded[..., :37, :53])


@pytest.mark.parametrize("kind", ["adapnet", "ssma"])
def test_optimize_for_inference_keeps_the_outputs(kind: str) -> None:
    torch.manual_seed(0)
    if kind == "adapnet":
        model = ssma.adapnet_pp(num_classes=3, backbone="resnet50", width=0.125, rates="paper")
        inputs = (torch.randn(1, 3, 48, 80),)
    else:
        model = ssma.ssma(num_classes=3, backbone="resnet18", width=0.25, depth_channels=2)
        inputs = (torch.randn(1, 3, 48, 80), torch.randn(1, 2, 48, 80))
    randomise_batchnorm(model)
    model.train()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    with torch.no_grad():
        fast = model.optimize_for_inference()
        assert model.training and not fast.training
        got = fast(*inputs)["out"]
        expected = model.eval()(*inputs)["out"]
    assert not any(isinstance(m, nn.BatchNorm2d) for m in fast.modules())
    assert not any(p.requires_grad for p in fast.parameters())
    torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-4)
    with pytest.raises(RuntimeError, match="optimize_for_inference"):
        fast.train()
    # a new module: the input keeps its BatchNorms and weights and still trains
    state = model.state_dict()
    assert state.keys() == before.keys() and all(torch.equal(state[k], v) for k, v in before.items())
    assert sum(isinstance(m, nn.BatchNorm2d) for m in model.modules()) > 10
    model.train()
    assert set(model(*(torch.cat([x, x]) for x in inputs))) == {"out", "aux_4", "aux_8"}


def test_builders_take_keyword_arguments_only() -> None:
    with pytest.raises(TypeError):
        build_body("resnet18", 3)  # type: ignore[misc]
    with pytest.raises(TypeError):
        ssma.build_encoder("resnet18", 3)  # type: ignore[misc]
    with pytest.raises(TypeError):
        ssma.ssma(19, "resnet18")  # type: ignore[misc]
    with pytest.raises(TypeError, match="weights"):  # torchvision's name: weights_backbone
        ssma.adapnet_pp(backbone="resnet18", weights="imagenet")  # type: ignore[call-arg]


def _expert(seed: int, in_channels: int = 3) -> ssma.AdapNetPP:
    torch.manual_seed(seed)
    model = ssma.adapnet_pp(num_classes=4, backbone="resnet18", width=0.25, in_channels=in_channels)
    randomise_batchnorm(model, seed)
    return model


def test_load_and_freeze_experts() -> None:
    rgb, depth = _expert(1), _expert(2, in_channels=1)
    model = ssma.ssma(num_classes=4, backbone="resnet18", width=0.25, depth_channels=1)
    model.load_experts(rgb.state_dict(), depth.state_dict())
    for expert, encoder in ((rgb, model.rgb_encoder), (depth, model.depth_encoder)):
        for k, v in expert.encoder.state_dict().items():
            assert torch.equal(encoder.state_dict()[k], v), k

    model.freeze_experts()
    model.train()
    assert not model.rgb_encoder.training and not model.depth_encoder.training
    assert model.decoder.training and model.fusion.training
    frozen = {k: v.clone() for k, v in model.state_dict().items() if k.split(".")[0].endswith("_encoder")}
    others = {k: v.clone() for k, v in model.state_dict().items() if k.startswith(("decoder.", "fusion."))}
    trainable = [p for p in model.parameters() if p.requires_grad]
    assert trainable and all(not p.requires_grad for p in model.rgb_encoder.parameters())
    optimizer = torch.optim.Adam(trainable, lr=1e-2)
    for _ in range(2):
        out = model(torch.randn(2, 3, 32, 48), torch.randn(2, 1, 32, 48))
        loss = out["out"].square().mean() + 0.6 * out["aux_4"].square().mean() + 0.5 * out["aux_8"].square().mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    state = model.state_dict()
    for k, v in frozen.items():  # weights and BatchNorm statistics (running mean/var, batch counter)
        assert torch.equal(state[k], v), k
    assert any(not torch.equal(state[k], v) for k, v in others.items())
    model.eval()
    model.train()
    assert not model.rgb_encoder.training


def test_load_experts_refuses_foreign_state_dicts() -> None:
    model = ssma.ssma(num_classes=4, backbone="resnet18", width=0.25)
    with pytest.raises(ValueError, match="encoder"):
        model.load_experts({"weight": torch.zeros(1)}, _expert(2).state_dict())
    with pytest.raises(RuntimeError):  # another input channel count: shapes differ
        model.load_experts(_expert(1).state_dict(), _expert(2, in_channels=1).state_dict())


def test_multiscale_units_and_rates() -> None:
    body = build_body(backbone="resnet50", rates="paper")
    rates = {(b, u + 1): m.conv2.rate for b in (1, 2, 3, 4) for u, m in enumerate(getattr(body, f"layer{b}"))
             if isinstance(m.conv2, MultiscaleConv2d)}
    assert rates == {(2, 4): 2, (3, 3): 2, (3, 4): 4, (3, 5): 8, (3, 6): 16}
    assert all(m.conv2.dilation == (2, 2) for m in body.layer4)
    light = build_body(backbone="resnet18", width=0.25)
    assert isinstance(light.layer2[1].conv2, MultiscaleConv2d) and isinstance(light.layer3[1].conv2, MultiscaleConv2d)
    assert all(m.conv1.dilation == (2, 2) and m.conv2.dilation == (2, 2) for m in light.layer4)
    c1, c2, c3, c4 = light(torch.randn(1, 3, 64, 96))
    assert [t.shape[-2:] for t in (c1, c2, c3, c4)] == [(16, 24), (8, 12), (4, 6), (4, 6)]
    assert isinstance(light.layer4[-1].bn2, backbone.BatchNormDropout)


def test_multiscale_conv_splits_dilations_by_output_channel() -> None:
    conv = MultiscaleConv2d(4, 6, rate=3)
    x = torch.randn(1, 4, 9, 11)
    y = conv(x)
    w = conv.weight
    torch.testing.assert_close(y[:, :3], nn.functional.conv2d(x, w[:3], padding=1))
    torch.testing.assert_close(y[:, 3:], nn.functional.conv2d(x, w[3:], padding=3, dilation=3))


@pytest.mark.parametrize("in_channels", [1, 4])
def test_adapted_first_conv_keeps_the_response_to_grey_images(in_channels: int) -> None:
    w = torch.randn(8, 3, 7, 7)
    grey = torch.rand(1, 1, 16, 16)
    expected = nn.functional.conv2d(grey.expand(-1, 3, -1, -1), w)
    got = nn.functional.conv2d(grey.expand(-1, in_channels, -1, -1), adapt_first_conv(w, in_channels))
    torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-4)


class _FakeWeights:
    url = "https://download.pytorch.org/models/resnet18-f37072fd.pth"

    def __init__(self, state=None):
        self.state = state

    def get_state_dict(self, **kwargs):
        if self.state is None:
            raise urllib.error.URLError("no network")
        return self.state


def test_imagenet_weights_load_strictly_through_the_weights_api(monkeypatch: pytest.MonkeyPatch) -> None:
    reference = torchvision.models.resnet18()
    monkeypatch.setitem(backbone._WEIGHTS, "resnet18", _FakeWeights(reference.state_dict()))
    body = build_body(backbone="resnet18", weights_backbone="imagenet")
    torch.testing.assert_close(body.layer3[1].conv2.weight, reference.layer3[1].conv2.weight)
    depth = build_body(backbone="resnet18", in_channels=1, weights_backbone="imagenet")
    torch.testing.assert_close(depth.conv1.weight, reference.conv1.weight.sum(dim=1, keepdim=True))
    with pytest.raises(ValueError, match="width"):
        build_body(backbone="resnet18", width=0.5, weights_backbone="imagenet")


def test_imagenet_weights_offline_say_what_to_download(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    monkeypatch.setitem(backbone._WEIGHTS, "resnet18", _FakeWeights())
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path))
    with pytest.raises(ssma.WeightsUnavailableError) as e:
        ssma.adapnet_pp(backbone="resnet18", weights_backbone="imagenet")
    message = str(e.value)
    assert "\n" not in message and _FakeWeights.url in message and str(tmp_path / "checkpoints") in message


def test_bad_arguments_name_the_choices() -> None:
    with pytest.raises(ValueError, match="resnet18"):
        ssma.adapnet_pp(backbone="vgg16")
    with pytest.raises(ValueError, match="released"):
        ssma.adapnet_pp(backbone="resnet18", rates="huge")


def test_stage_two_key_maps_cover_the_experts() -> None:
    """The engine's init key maps {"encoder.": "rgb_encoder."} / {"encoder.": "depth_encoder."} find every
    AdapNet++ encoder key in SSMA with the same shape (strict init works)."""
    with torch.device("meta"):
        expert = ssma.adapnet_pp(num_classes=19, in_channels=1).state_dict()
        fused = ssma.ssma(num_classes=19, depth_channels=1).state_dict()
    encoder_keys = [k for k in expert if k.startswith("encoder.")]
    assert len(encoder_keys) > 300
    for prefix in ("rgb_encoder.", "depth_encoder."):
        for k in encoder_keys:
            target = prefix + k[len("encoder."):]
            if prefix == "rgb_encoder." and k == "encoder.body.conv1.weight":
                assert fused[target].shape[1] == 3  # the RGB expert is a 3-channel AdapNet++
                continue
            assert fused[target].shape == expert[k].shape, target
    assert {k.split(".")[0] for k in fused} == {"rgb_encoder", "depth_encoder", "fusion", "decoder"}
