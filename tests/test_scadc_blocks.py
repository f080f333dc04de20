"""SCADC's layers with fewer full-resolution buffers (the bias inside SAConv's convolution, in-place ReLU and adds,
the APC's masks applied in place at inference) give the released formulas' outputs bit for bit, and gradients."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F  # noqa: N812

from scadc import SCADCConfig, build_scadc
from scadc.blocks import Hourglass, SAConv
from scadc.model import APC


def _reference_saconv(layer: SAConv, x: torch.Tensor, m: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The official layout written out: ``y = conv3x3(x * m) [* 9 / sum(m)] + b``, ReLU, the mask max-pooled."""
    y = F.conv2d(x * m, layer.conv.weight, None, padding=1)
    if layer.normalise:
        count = F.avg_pool2d(m, 3, stride=1, padding=1, count_include_pad=True) * 9.0
        y = y * (9.0 / count.clamp(min=1.0))
    y = y + layer.bias.view(1, -1, 1, 1)
    if layer.relu:
        y = F.relu(y)
    return y, F.max_pool2d(m, 3, stride=1, padding=1)


def _reference_hourglass(hg: Hourglass, x, presqu=None, postsqu=None):
    pre = hg.pre(hg.down1(x))
    pre = F.relu(pre + postsqu) if postsqu is not None else F.relu(pre)
    b = hg.mid(hg.down2(pre))
    post = F.relu(hg.up1(b) + (presqu if presqu is not None else pre))
    return hg.up2(post), pre, post


def _sparse(shape, seed=0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    x = torch.where(torch.rand(shape, generator=g) < 0.2, 3 + 50 * torch.rand(shape, generator=g), torch.zeros(()))
    return x, (x[:, :1] > 0).float()


@pytest.mark.parametrize("normalise", [False, True])
@pytest.mark.parametrize("relu", [False, True])
def test_saconv_is_the_official_formula(normalise, relu):
    torch.manual_seed(0)
    layer = SAConv(4, 6, normalise=normalise, relu=relu)
    with torch.no_grad():
        layer.bias.uniform_(-1, 1)
    x, m = _sparse((2, 4, 20, 28))
    for context in (torch.no_grad, torch.inference_mode):
        with context():
            expected = _reference_saconv(layer, x, m)
            x_copy = x.clone()
            got = layer(x_copy, m, consume_input=True)  # masked in place: the caller said it is a temporary
            assert torch.equal(got[0], expected[0]) and torch.equal(got[1], expected[1])
            assert torch.equal(x_copy, x * m)
            kept = x.clone()
            assert torch.equal(layer(kept, m)[0], expected[0]) and torch.equal(kept, x)  # not consumed: untouched
    # with autograd recording, the input is never modified and the gradients are those of the formula
    xg = x.clone().requires_grad_(True)
    y, _ = layer(xg, m, consume_input=True)
    y.square().mean().backward()
    grads = [xg.grad.clone(), *(p.grad.clone() for p in layer.parameters())]
    xg.grad = None
    layer.zero_grad()
    y_ref, _ = _reference_saconv(layer, xg, m)
    y_ref.square().mean().backward()
    assert torch.equal(y, y_ref) and torch.equal(xg.detach(), x)
    for a, b in zip(grads, [xg.grad, *(p.grad for p in layer.parameters())]):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_hourglass_and_apc_are_the_released_forward():
    torch.manual_seed(0)
    hg = Hourglass(8).eval()
    x = torch.randn(1, 8, 16, 24)
    pre_in, post_in = torch.randn(1, 16, 8, 12), torch.randn(1, 16, 8, 12)
    with torch.no_grad():
        for args in ((x,), (x, pre_in, post_in)):
            for a, b in zip(hg(*args), _reference_hourglass(hg, *args)):
                assert torch.equal(a, b)
    apc = APC(16)
    sparse, mask = _sparse((1, 1, 24, 32), seed=1)
    kept = sparse.clone()
    with torch.inference_mode():
        got = apc(sparse, mask)
        xx, mm = sparse, mask
        for layer in apc.layers:
            xx, mm = _reference_saconv(layer, xx, mm)
        assert torch.equal(got, F.softmax(xx, dim=1)[:, 1:2])
    assert torch.equal(sparse, kept)  # the caller's sparse map is never written


def test_scadc_trains_and_its_fast_form_runs_with_the_in_place_layers():
    """A training step through the in-place ReLUs and adds (autograd would refuse a saved tensor modified in place)
    and the fast form agreeing with the eval form."""
    torch.manual_seed(0)
    net = build_scadc(SCADCConfig(width=8, apc_width=8, stages=2))
    g = torch.Generator().manual_seed(2)
    stereo, lidar = 5 + 40 * torch.rand(2, 1, 32, 48, generator=g), 5 + 40 * torch.rand(2, 1, 32, 48, generator=g)
    sparse = torch.where(torch.rand(2, 1, 32, 48, generator=g) < 0.1, lidar, torch.zeros(()))
    out = net(stereo, lidar, sparse)
    out.depth.mean().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in net.parameters() if p.requires_grad)
    net.eval()
    with torch.inference_mode():
        eval_depth = net(stereo, lidar, sparse).depth
        fast_depth = net.optimize_for_inference()(stereo, lidar, sparse).depth
    torch.testing.assert_close(fast_depth, eval_depth, rtol=1e-4, atol=1e-4 * float(eval_depth.abs().max()))
