"""The SCADC network: attentional point confidence (APC), confidence-weighted fusion, stem, stacked hourglasses and
heads with accumulated outputs (Wu & Neumann, ICASSP 2021; the released code's wiring).

Inputs are metric maps ``[B,1,H,W]`` float32 in metres: ``stereo`` (D_stereo), ``lidar`` (D_lidar, a lidar
completion) and ``sparse`` (the raw projected lidar, 0 = empty; its mask is ``sparse > 0``). No normalisation, as
released. H and W that are not multiples of 4 are padded at the bottom and right (stereo and lidar by edge
replication, sparse with zeros) and every output is cropped back, so any size is accepted.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F  # noqa: N812 (the PyTorch convention)
from torch import nn

from scadc.blocks import ConvBN, Head, Hourglass, SAConv

CONFIDENCE_KINDS = ("softmax", "sigmoid")
CONFIDENCE_LOSS_PIXELS = ("masked", "all")


@dataclass(frozen=True)
class SCADCConfig:
    """Every choice that shapes a SCADC network and its losses; the defaults are the released network.

    Attributes:
        width: trunk channels at full resolution (32 released); hourglasses use twice as many inside.
        apc_width: hidden channels of the APC branch (64 released).
        stages: number of hourglasses and heads (3 released); the last stage is the prediction.
        sparsity_normalised: apply SAConv's sparsity normaliser ``9 / sum(m)`` (computed, unused when released).
        confidence: ``"softmax"`` (released: two channels after a ReLU, softmax, channel 1 = M_lidar) or
            ``"sigmoid"`` (one channel, no ReLU before the sigmoid, bias initialised to ``confidence_prior``).
        confidence_prior: the sigmoid variant's initial M_lidar (0 < p < 1).
        residual_heads: each head predicts a correction (metres) added to the previous stage, the first to the
            fused input D_f; the last 1x1 convolution of each head starts at zero, so the network starts at D_f.
            Released: the first head predicts absolute depth.
        guide_sigma: pixels; the Gaussian of the guiding confidence M_g (0.6 released, about 0.85 as the paper
            describes: one half at 1 px).
        confidence_loss: ``"masked"`` (released: Lc over pixels where M_g > 0) or ``"all"`` (the paper's Lc).
        fill_holes: where one input map has no estimate (0), use the other's value before the fusion (both 0 stays
            0). Released: off (PSMNet and SSDC maps are dense); a stereo matcher with holes (SGBM) needs it, or its
            holes enter the fusion as obstacles at 0 m.
        confidence_loss_weight: the weight of Lc in the total loss (1 released and in the paper). The depth terms
            are MSEs in square metres (tens on driving scenes), Lc one of values in [0, 1]: at weight 1 the depth
            terms alone steer M_lidar.
    """

    width: int = 32
    apc_width: int = 64
    stages: int = 3
    sparsity_normalised: bool = False
    confidence: str = "softmax"
    confidence_prior: float = 0.5
    residual_heads: bool = False
    guide_sigma: float = 0.6
    confidence_loss: str = "masked"
    confidence_loss_weight: float = 1.0
    fill_holes: bool = False

    def __post_init__(self) -> None:
        if self.width < 1 or self.apc_width < 1 or self.stages < 1:
            raise ValueError(f"SCADCConfig: width, apc_width and stages must be >= 1 (got {self.width}, "
                             f"{self.apc_width}, {self.stages})")
        if self.confidence not in CONFIDENCE_KINDS:
            raise ValueError(f"SCADCConfig.confidence {self.confidence!r}: use one of {', '.join(CONFIDENCE_KINDS)}")
        if not 0.0 < self.confidence_prior < 1.0:
            raise ValueError(f"SCADCConfig.confidence_prior {self.confidence_prior}: must lie in (0, 1)")
        if self.guide_sigma <= 0:
            raise ValueError(f"SCADCConfig.guide_sigma {self.guide_sigma}: must be > 0")
        if self.confidence_loss not in CONFIDENCE_LOSS_PIXELS:
            raise ValueError(f"SCADCConfig.confidence_loss {self.confidence_loss!r}: use one of "
                             f"{', '.join(CONFIDENCE_LOSS_PIXELS)}")
        if self.confidence_loss_weight < 0:
            raise ValueError(f"SCADCConfig.confidence_loss_weight {self.confidence_loss_weight}: must be >= 0")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SCADCConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error naming them."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"SCADCConfig: unknown key(s) {', '.join(unknown)} (valid: {', '.join(sorted(known))})")
        return cls(**data)


def fill_holes(stereo: torch.Tensor, lidar: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Each map's holes (0) take the other map's value (see :attr:`SCADCConfig.fill_holes`)."""
    return torch.where(stereo > 0, stereo, lidar), torch.where(lidar > 0, lidar, stereo)


class SCADCOutput(NamedTuple):
    """What :class:`SCADC` returns (a NamedTuple, so tracing and ONNX export see plain tensors).

    Attributes:
        depth: ``[B,1,H,W]`` metres, the last stage (the prediction; not clamped).
        stages: every stage's ``[B,1,H,W]`` output, first to last.
        confidence: ``[B,1,H,W]`` M_lidar in [0, 1] (M_stereo = 1 - M_lidar).
        fused: ``[B,1,H,W]`` D_f = M_stereo * D_stereo + M_lidar * D_lidar, metres.
    """

    depth: torch.Tensor
    stages: tuple[torch.Tensor, ...]
    confidence: torch.Tensor
    fused: torch.Tensor


class APC(nn.Module):
    """Attentional point confidence: four SAConvs over ``(sparse, mask)`` at full resolution -> M_lidar.

    ``kind="softmax"`` (released): ``1->a->a->2->2``, every SAConv followed by ReLU, softmax over the two channels,
    channel 1 = M_lidar. ``kind="sigmoid"``: ``1->a->a->a/4->1``, no ReLU on the last, sigmoid; the last bias
    starts at ``logit(prior)``.
    """

    def __init__(self, width: int = 64, kind: str = "softmax", normalise: bool = False, prior: float = 0.5) -> None:
        super().__init__()
        if kind == "softmax":
            chans, last_relu = (1, width, width, 2, 2), True
        else:
            chans, last_relu = (1, width, width, max(width // 4, 1), 1), False
        self.kind = kind
        self.layers = nn.ModuleList(
            SAConv(chans[i], chans[i + 1], normalise=normalise, relu=(i < 3 or last_relu)) for i in range(4))
        if kind == "sigmoid":
            with torch.no_grad():
                self.layers[-1].bias.fill_(math.log(prior / (1.0 - prior)))

    def forward(self, sparse: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        x, m = sparse, mask
        for layer in self.layers:
            x, m = layer(x, m)
        if self.kind == "softmax":
            return F.softmax(x, dim=1)[:, 1:2]
        return torch.sigmoid(x)


class Stem(nn.Module):
    """``f1 = ReLU(BN(conv3x3 1->c))``; ``f2 = ReLU(BN(conv3x3 c->c))(f1) + f1``."""

    def __init__(self, width: int) -> None:
        super().__init__()
        self.conv1 = ConvBN(1, width)
        self.conv2 = ConvBN(width, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f1 = self.conv1(x)
        return self.conv2(f1) + f1


class SCADC(nn.Module):
    """Scene-completeness-aware depth completion.

    Args:
        apc: the confidence branch (:class:`APC`).
        stem: :class:`Stem`.
        hourglasses: ``stages`` :class:`Hourglass` modules.
        heads: one :class:`Head` per hourglass.
        residual_heads: the first head's output is added to D_f (see :class:`SCADCConfig`).
        fill_inputs: fill each input map's holes from the other (:func:`fill_holes`).
        config: kept for checkpoints (``model.config``); the constructor reads nothing else from it.
    """

    def __init__(self, apc: APC, stem: Stem, hourglasses: list[Hourglass], heads: list[Head],
                 residual_heads: bool = False, config: SCADCConfig | None = None, fill_inputs: bool = False) -> None:
        super().__init__()
        if len(hourglasses) != len(heads) or not heads:
            raise ValueError(f"SCADC: {len(hourglasses)} hourglasses and {len(heads)} heads (need equal, >= 1)")
        self.apc = apc
        self.stem = stem
        self.hourglasses = nn.ModuleList(hourglasses)
        self.heads = nn.ModuleList(heads)
        self.residual_heads = residual_heads
        self.fill_inputs = fill_inputs
        self.config = config
        self.channels_last = False  # set by optimize_for_inference
        self.inference_only = False  # set by optimize_for_inference: train() raises

    def forward(self, stereo: torch.Tensor, lidar: torch.Tensor, sparse: torch.Tensor) -> SCADCOutput:
        """Args: ``[B,1,H,W]`` metres each (``sparse``: 0 = no return). Returns :class:`SCADCOutput`."""
        if stereo.dim() != 4 or stereo.shape[1] != 1 or lidar.shape != stereo.shape or sparse.shape != stereo.shape:
            raise ValueError(f"SCADC: stereo, lidar and sparse must all be [B,1,H,W]; got {tuple(stereo.shape)}, "
                             f"{tuple(lidar.shape)}, {tuple(sparse.shape)}")
        H, W = stereo.shape[-2:]
        if isinstance(H, int) and H % 4 == 0 and W % 4 == 0:  # eager and already aligned: no copies
            return self._forward(stereo, lidar, sparse)
        # no branch on the padding amounts, so that torch.export keeps H and W symbolic (ONNX, dynamic sizes)
        ph, pw = (4 - H % 4) % 4, (4 - W % 4) % 4
        stereo = F.pad(stereo, (0, pw, 0, ph), mode="replicate")
        lidar = F.pad(lidar, (0, pw, 0, ph), mode="replicate")
        sparse = F.pad(sparse, (0, pw, 0, ph))
        out = self._forward(stereo, lidar, sparse)
        return SCADCOutput(out.depth[..., :H, :W], tuple(s[..., :H, :W] for s in out.stages),
                           out.confidence[..., :H, :W], out.fused[..., :H, :W])

    def _forward(self, stereo: torch.Tensor, lidar: torch.Tensor, sparse: torch.Tensor) -> SCADCOutput:
        if self.fill_inputs:
            stereo, lidar = fill_holes(stereo, lidar)
        mask = (sparse > 0).to(sparse.dtype)
        m_lidar = self.apc(sparse, mask)
        fused = (1.0 - m_lidar) * stereo + m_lidar * lidar
        x = fused.contiguous(memory_format=torch.channels_last) if self.channels_last else fused
        f2 = self.stem(x)
        stages = []
        prev = fused if self.residual_heads else None
        pre1 = post = None
        feat = f2
        for k, (hg, head) in enumerate(zip(self.hourglasses, self.heads)):
            o, pre, post = hg(feat, pre1, post)
            if k == 0:
                pre1 = pre
            o = o + f2
            s = head(o)
            if prev is not None:
                s = s + prev
            stages.append(s)
            prev = s
            feat = o
        return SCADCOutput(stages[-1], tuple(stages), m_lidar, fused)

    def train(self, mode: bool = True) -> SCADC:
        if mode and self.inference_only:
            raise RuntimeError("this network is the inference form optimize_for_inference() made and cannot train")
        return super().train(mode)

    def optimize_for_inference(self, channels_last: bool = True) -> SCADC:
        """A copy for fast inference (same outputs up to float rounding); this network is left untouched.

        See :func:`scadc.inference.optimize_for_inference`: eval mode, BN folded, each head's 1x1 convolutions
        collapsed, optionally channels_last; the copy is inference-only (its ``train()`` raises).
        """
        from scadc.inference import optimize_for_inference

        return optimize_for_inference(self, channels_last=channels_last)


def build_scadc(config: SCADCConfig = SCADCConfig()) -> SCADC:
    """The network a :class:`SCADCConfig` describes (the default is the released architecture)."""
    c = config
    return SCADC(
        apc=APC(c.apc_width, c.confidence, c.sparsity_normalised, c.confidence_prior),
        stem=Stem(c.width),
        hourglasses=[Hourglass(c.width) for _ in range(c.stages)],
        heads=[Head(c.width, zero_init=c.residual_heads) for _ in range(c.stages)],
        residual_heads=c.residual_heads,
        config=c,
        fill_inputs=c.fill_holes,
    )
