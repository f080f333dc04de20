"""SCADC model: official parity, variants, the fast inference form, losses (tiny CPU sizes)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch

from scadc import SCADCConfig, build_scadc, convert_official_state_dict, load_official_checkpoint
from scadc.inference import collapse_1x1, fold_bn
from scadc.losses import guide_confidence, scadc_loss

REPO = Path(__file__).resolve().parent.parent
_CANDIDATES = [Path(p) for p in filter(None, [os.environ.get("DEPTHSEG_SCADC_OFFICIAL")])] + [
    REPO.parent / "shared" / "scadc_official", REPO.parent.parent / "shared" / "scadc_official"]


@pytest.fixture(scope="module")
def official() -> Path:
    for path in _CANDIDATES:
        if (path / "latest_net_SCADCNet.pth").is_file():
            return path
    pytest.skip(f"official SCADC files not found at {', '.join(map(str, _CANDIDATES))} "
                "(set DEPTHSEG_SCADC_OFFICIAL)")


def _rel_err(a: torch.Tensor, ref: np.ndarray) -> float:
    return float(np.abs(a.detach().numpy().reshape(ref.shape) - ref).max() / np.abs(ref).max())


def _inputs(B=1, H=32, W=48, seed=0):
    g = torch.Generator().manual_seed(seed)
    stereo = 5 + 40 * torch.rand(B, 1, H, W, generator=g)
    lidar = 5 + 40 * torch.rand(B, 1, H, W, generator=g)
    sparse = torch.where(torch.rand(B, 1, H, W, generator=g) < 0.1, lidar, torch.zeros(()))
    sparse[..., : H // 3, :] = 0  # no lidar in the upper scene
    return stereo, lidar, sparse


@pytest.mark.parametrize("state, ref", [("latest_net_SCADCNet.pth", "scadc_official_dev.npz"),
                                        ("scadc_random_dev_state_dict.pth", "scadc_random_dev.npz")])
def test_official_parity(official, state, ref):
    torch.set_num_threads(1)
    model = load_official_checkpoint(official / state)
    assert not model.training
    data = np.load(official / ref)
    # the reference frame is 176x608; its bottom-left 64x96 crop keeps the test fast but cannot match the full
    # frame's outputs near the crop's edges, so the full frame is used here
    x = [torch.from_numpy(data[k])[None, None] for k in ("stereo", "lidar", "sparse")]
    fast = model.optimize_for_inference()
    with torch.no_grad():
        for net in (model, fast):
            out = net(*x)
            errs = [_rel_err(s, data[k]) for s, k in zip(out.stages, ("s1", "s2", "s3"))]
            errs.append(_rel_err(out.confidence, data["m_lidar"]))
            assert max(errs) <= 1e-4, errs
            assert torch.equal(out.depth, out.stages[-1])


def test_released_confidence_is_constant(official):
    """The released checkpoint's APC is dead: M_lidar = 0.1227 at every pixel (the reference note)."""
    model = load_official_checkpoint(official / "latest_net_SCADCNet.pth")
    with torch.no_grad():
        conf = model(*_inputs()).confidence
    assert float(conf.std()) < 1e-6 and abs(float(conf.mean()) - 0.1227) < 1e-3


def test_converter_names_and_refusals(official):
    state = torch.load(official / "latest_net_SCADCNet.pth", weights_only=True)
    converted = convert_official_state_dict(state)
    assert set(converted) == set(build_scadc().state_dict())
    assert "heads.2.3.bias" in converted and "apc.layers.3.conv.weight" in converted
    with pytest.raises(KeyError, match="not an official SCADC key"):
        convert_official_state_dict({"extra.weight": torch.zeros(1)})


def test_load_refuses_foreign_file(tmp_path):
    path = tmp_path / "x.pth"
    torch.save({"sa1.0.sparse_conv.bias": torch.zeros(3)}, path)
    with pytest.raises(ValueError, match="x.pth"):
        load_official_checkpoint(path)


def test_default_is_released_architecture():
    model = build_scadc()
    assert sum(p.numel() for p in model.parameters()) == 637_739


@pytest.mark.parametrize("config", [
    SCADCConfig(width=8, apc_width=8),
    SCADCConfig(width=8, apc_width=8, stages=2, confidence="sigmoid", confidence_prior=0.3,
                sparsity_normalised=True, residual_heads=True),
])
def test_tiny_forward_backward(config):
    torch.manual_seed(0)
    model = build_scadc(config).train()
    stereo, lidar, sparse = _inputs(B=2)
    out = model(stereo, lidar, sparse)
    assert len(out.stages) == config.stages and out.depth.shape == (2, 1, 32, 48)
    assert out.confidence.shape == (2, 1, 32, 48) and ((out.confidence >= 0) & (out.confidence <= 1)).all()
    guide = guide_confidence(sparse, config.guide_sigma)
    terms = scadc_loss(out, lidar, guide, pixels=config.confidence_loss)
    assert set(terms) == {f"l{k}" for k in range(1, config.stages + 1)} | {"lc", "total"}
    terms["total"].backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert model.apc.layers[0].conv.weight.grad.abs().sum() > 0  # the confidence branch learns
    if config.residual_heads:
        with torch.no_grad():
            out = model.eval()(stereo, lidar, sparse)
        assert torch.allclose(out.depth, out.fused)  # zero-initialised corrections: starts at D_f
        far = out.confidence[..., :6, :]  # no lidar within the APC's 4-pixel reach: the prior alone
        assert torch.allclose(far, torch.full_like(far, 0.3), atol=1e-5)


def test_sizes_not_divisible_by_four_are_padded_and_cropped():
    model = build_scadc(SCADCConfig(width=8, apc_width=8)).eval()
    stereo, lidar, sparse = _inputs(H=34, W=45)
    with torch.no_grad():
        out = model(stereo, lidar, sparse)
    assert out.depth.shape == (1, 1, 34, 45) and all(s.shape == (1, 1, 34, 45) for s in out.stages)
    with pytest.raises(ValueError, match=r"\[B,1,H,W\]"):
        model(stereo[:, 0], lidar[:, 0], sparse[:, 0])


@pytest.mark.parametrize("config", [SCADCConfig(width=8, apc_width=8),
                                    SCADCConfig(width=8, apc_width=8, confidence="sigmoid", residual_heads=True,
                                                sparsity_normalised=True)])
def test_optimize_for_inference_same_outputs(config):
    torch.manual_seed(1)
    model = build_scadc(config)
    for m in model.modules():  # non-trivial BN statistics and head weights
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
            m.weight.data.uniform_(0.5, 1.5)
            m.bias.data.uniform_(-0.2, 0.2)
        if isinstance(m, torch.nn.Conv2d) and m.kernel_size == (1, 1):
            m.weight.data.normal_(0, 0.2)
    model.eval()
    fast = model.optimize_for_inference()
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fast.modules())
    assert all(len(h) == 2 for h in fast.heads)
    x = _inputs(H=36, W=44)
    with torch.no_grad():
        a, b = model(*x), fast(*x)
    for s, t in zip((*a.stages, a.confidence), (*b.stages, b.confidence)):
        assert torch.allclose(s, t, rtol=1e-4, atol=1e-4 * float(s.abs().max()))
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())  # the original is untouched
    with pytest.raises(RuntimeError, match="optimize_for_inference"):  # the copy is inference-only
        fast.train()
    model.train()
    assert model.training and not fast.training


def test_fold_and_collapse_known_answers():
    conv = torch.nn.ConvTranspose2d(2, 3, 3, stride=2, padding=1, output_padding=1, bias=False)
    bn = torch.nn.BatchNorm2d(3).eval()
    bn.running_mean.fill_(0.5)
    bn.running_var.fill_(4.0)
    x = torch.randn(1, 2, 4, 4)
    assert torch.allclose(fold_bn(conv, bn)(x), bn(conv(x)), atol=1e-5)
    chain = [torch.nn.Conv2d(4, 4, 1), torch.nn.Conv2d(4, 2, 1)]
    x = torch.randn(1, 4, 3, 3)
    assert torch.allclose(collapse_1x1(chain)(x), chain[1](chain[0](x)), atol=1e-5)


def test_guide_confidence_values():
    sparse = torch.zeros(5, 5)
    sparse[2, 2] = 10.0
    g = guide_confidence(sparse, 0.6)
    assert g[2, 2] == 1 and abs(float(g[2, 3]) - 0.249) < 1e-3 and abs(float(g[1, 1]) - 0.062) < 1e-3
    assert g[0].sum() == 0
    assert abs(float(guide_confidence(sparse, 0.8493)[2, 1]) - 0.5) < 1e-3
    sparse[2, 3] = 5.0
    assert guide_confidence(sparse, 0.6).max() == 1  # clipped at 1


def test_loss_masks_and_empty_targets():
    model = build_scadc(SCADCConfig(width=4, apc_width=4, stages=1))
    stereo, lidar, sparse = _inputs()
    out = model(stereo, lidar, sparse)
    terms = scadc_loss(out, torch.zeros_like(lidar), torch.zeros_like(lidar), pixels="masked")
    assert terms["l1"] == 0 and terms["lc"] == 0 and torch.isfinite(terms["total"])
    all_px = scadc_loss(out, lidar, torch.zeros_like(lidar), pixels="all")["lc"]
    assert torch.allclose(all_px, (out.confidence ** 2).mean())


def test_fill_holes_takes_the_other_map_and_is_a_no_op_on_dense_inputs():
    stereo, lidar, sparse = _inputs()
    torch.manual_seed(0)
    plain = build_scadc(SCADCConfig(width=4, apc_width=4, stages=1, confidence="sigmoid")).eval()
    filling = build_scadc(SCADCConfig(width=4, apc_width=4, stages=1, confidence="sigmoid", fill_holes=True)).eval()
    filling.load_state_dict(plain.state_dict())
    with torch.no_grad():
        assert torch.equal(plain(stereo, lidar, sparse).depth, filling(stereo, lidar, sparse).depth)
        holey = stereo.clone()
        holey[..., :4, :] = 0  # a stereo hole over the top rows
        out = filling(holey, lidar, sparse)
        assert torch.allclose(out.fused[..., :4, :], lidar[..., :4, :])  # the hole is the lidar map, not 0 m
        assert torch.equal(out.fused[..., 4:, :], plain(stereo, lidar, sparse).fused[..., 4:, :])
        assert not torch.allclose(plain(holey, lidar, sparse).fused[..., :4, :], lidar[..., :4, :])


def test_confidence_weight_scales_only_lc_in_the_total():
    model = build_scadc(SCADCConfig(width=4, apc_width=4, stages=2, confidence="sigmoid"))
    stereo, lidar, sparse = _inputs()
    out = model(stereo, lidar, sparse)
    guide = guide_confidence(sparse)
    one = scadc_loss(out, lidar, guide, pixels="all")
    ten = scadc_loss(out, lidar, guide, pixels="all", confidence_weight=10.0)
    assert torch.equal(one["lc"], ten["lc"]) and torch.equal(one["l2"], ten["l2"])
    assert torch.allclose(ten["total"], one["l1"] + one["l2"] + 10.0 * one["lc"])
    with pytest.raises(ValueError, match="confidence_loss_weight"):
        SCADCConfig(confidence_loss_weight=-1.0)


def test_config_round_trip_and_errors():
    c = SCADCConfig(width=16, confidence="sigmoid")
    assert SCADCConfig.from_dict(c.to_dict()) == c
    with pytest.raises(ValueError, match="unknown key"):
        SCADCConfig.from_dict({"widht": 3})
    with pytest.raises(ValueError, match="confidence"):
        SCADCConfig(confidence="tanh")
