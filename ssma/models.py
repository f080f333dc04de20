"""AdapNet++ (one modality) and SSMA (RGB + depth), and their public builders."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Literal

import torch
import torch.nn.functional as F  # noqa: N812 (the PyTorch convention)
from torch import nn

from ssma.backbone import build_body
from ssma.decoder import Decoder
from ssma.easpp import EASPP
from ssma.encoder import Encoder
from ssma.fusion import SSMAFusion
from ssma.inference import optimize_for_inference
from ssma.layers import scaled

#: input sizes are padded (zeros, bottom and right) to a multiple of this and the outputs cropped back.
MULTIPLE = 16


class _Segmenter(nn.Module):
    """Padding to a multiple of 16, cropping back, and the fast inference form shared by both models."""

    _inference_only = False
    _channels_last = False

    def optimize_for_inference(self, channels_last: bool = True) -> _Segmenter:
        """A copy for fast inference (same outputs up to float rounding); this model is left untouched.

        See :func:`ssma.inference.optimize_for_inference`: eval mode, every BatchNorm folded into its
        convolution, optionally channels-last; the copy is inference-only (its ``train()`` raises).
        """
        return optimize_for_inference(self, channels_last=channels_last)

    def train(self, mode: bool = True) -> _Segmenter:
        if mode and self._inference_only:
            raise RuntimeError("this model is the inference form optimize_for_inference() made and cannot train")
        return super().train(mode)

    def _prepare(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 4:
            raise ValueError(f"expected a [B, C, H, W] input, got shape {tuple(x.shape)}")
        h, w = x.shape[-2:]
        # always padded (a no-op copy at multiples of 16), so that traced/exported graphs keep H, W dynamic
        x = F.pad(x, (0, (-w) % MULTIPLE, 0, (-h) % MULTIPLE))
        if self._channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        return x

    @staticmethod
    def _crop(out: dict[str, torch.Tensor], h: int, w: int) -> dict[str, torch.Tensor]:
        return {k: v[..., :h, :w] for k, v in out.items()}


class AdapNetPP(_Segmenter):
    """AdapNet++ (Valada et al., IJCV 2019) for one modality.

    ``model(x [B, C, H, W]) -> {"out": [B, classes, H, W]}`` logits, plus ``"aux_4"`` and ``"aux_8"`` (the
    auxiliary logits of the 1/4 and 1/8 decoder stages, resized to H, W) in training mode. Any H, W works:
    the input is zero-padded at the bottom and right to a multiple of 16 and the outputs are cropped back.
    The inputs are expected normalised (RGB: ImageNet mean and std).

    Args:
        encoder: :class:`~ssma.encoder.Encoder` (body + eASPP + skips). decoder: :class:`~ssma.decoder.Decoder`.
    """

    def __init__(self, encoder: Encoder, decoder: Decoder) -> None:
        super().__init__()
        self.encoder = encoder
        self.decoder = decoder

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        h, w = x.shape[-2:]
        return self._crop(self.decoder(*self.encoder(self._prepare(x))), h, w)


class SSMA(_Segmenter):
    """SSMA: two AdapNet++ encoders ("experts", each with its own eASPP) fused by SSMA blocks at the eASPP outputs
    and at both skips, and the decoder with gated fused skips.

    ``model(rgb [B, C_rgb, H, W], depth [B, C_depth, H, W])`` returns the same dict as :class:`AdapNetPP`.

    Args:
        rgb_encoder, depth_encoder: :class:`~ssma.encoder.Encoder` s. fusion: :class:`~ssma.fusion.SSMAFusion`.
        decoder: a gated :class:`~ssma.decoder.Decoder`.
    """

    def __init__(self, rgb_encoder: Encoder, depth_encoder: Encoder, fusion: SSMAFusion, decoder: Decoder) -> None:
        super().__init__()
        self.rgb_encoder = rgb_encoder
        self.depth_encoder = depth_encoder
        self.fusion = fusion
        self.decoder = decoder
        self.experts_frozen = False

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> dict[str, torch.Tensor]:
        if rgb.shape[-2:] != depth.shape[-2:] or rgb.shape[0] != depth.shape[0]:
            raise ValueError(f"rgb {tuple(rgb.shape)} and depth {tuple(depth.shape)} differ in batch or size")
        h, w = rgb.shape[-2:]
        fused = self.fusion(self.rgb_encoder(self._prepare(rgb)), self.depth_encoder(self._prepare(depth)))
        return self._crop(self.decoder(*fused), h, w)

    def load_experts(self, rgb_state: Mapping[str, torch.Tensor], depth_state: Mapping[str, torch.Tensor]) -> None:
        """Initialise both encoders from stage-1 AdapNet++ state dicts (their ``encoder.*`` keys, ``strict``).

        Raises:
            ValueError: a state dict without ``encoder.`` keys; RuntimeError (torch): missing/unexpected keys or
                shapes that differ (e.g. another backbone or input channel count).
        """
        for name, state, encoder in (("rgb", rgb_state, self.rgb_encoder), ("depth", depth_state, self.depth_encoder)):
            sub = {k[len("encoder."):]: v for k, v in state.items() if k.startswith("encoder.")}
            if not sub:
                raise ValueError(f"the {name} state dict has no 'encoder.' keys: pass an AdapNet++ state_dict()")
            encoder.load_state_dict(sub, strict=True)

    def freeze_experts(self) -> None:
        """Freeze both encoders (the released protocol): no gradients for their weights, and they stay in eval
        mode (BatchNorm running statistics unchanged, dropout off) also after ``model.train()``."""
        for p in (*self.rgb_encoder.parameters(), *self.depth_encoder.parameters()):
            p.requires_grad_(False)
        self.experts_frozen = True
        self.train(self.training)

    def train(self, mode: bool = True) -> SSMA:
        super().train(mode)
        if self.experts_frozen:
            self.rgb_encoder.eval()
            self.depth_encoder.eval()
        return self


def build_encoder(*, backbone: str = "resnet50", in_channels: int = 3, width: float = 1.0,
                  weights_backbone: Literal["imagenet"] | None = None,
                  rates: Literal["released", "paper"] = "released", aspp_rates: Sequence[int] = (3, 6, 12),
                  dropout: float = 0.7) -> Encoder:
    """An AdapNet++ encoder (body + eASPP + 24-channel skips, all widths times ``width``); keyword arguments as
    :func:`adapnet_pp`."""
    body = build_body(backbone=backbone, in_channels=in_channels, width=width, rates=rates, dropout=dropout,
                      weights_backbone=weights_backbone)
    aspp = EASPP(body.channels[3], scaled(256, width), scaled(64, width), aspp_rates)
    return Encoder(body, aspp, scaled(24, width))


def adapnet_pp(*, num_classes: int = 19, backbone: str = "resnet50", in_channels: int = 3, width: float = 1.0,
               weights_backbone: Literal["imagenet"] | None = None,
               rates: Literal["released", "paper"] = "released", aspp_rates: Sequence[int] = (3, 6, 12),
               dropout: float = 0.7) -> AdapNetPP:
    """AdapNet++.

    Args (keyword-only):
        num_classes: output classes (19: Cityscapes / KITTI train ids).
        backbone: ``resnet50`` (the paper's) or the light ``resnet18`` / ``resnet34``.
        in_channels: input channels; other than 3 widens or narrows the first conv (with ImageNet weights: the
            mean of the RGB filters replicated and scaled by 3 / in_channels, :func:`ssma.backbone.adapt_first_conv`).
        width: multiplier of every channel count (body, eASPP, skips, decoder); 1.0 = the paper's.
        weights_backbone: ``"imagenet"``: torchvision's ImageNet weights for the body (torchvision's name for a
            backbone's weights; downloaded once into the torch hub cache; offline:
            :class:`ssma.backbone.WeightsUnavailableError` saying what to download where).
        rates: multiscale dilation rates, ``"released"`` (all 2) or ``"paper"`` (2, 4, 8, 16 in block 3).
        aspp_rates: eASPP rates, (3, 6, 12) or the Cityscapes models' (6, 12, 18).
        dropout: dropout probability after block 4 (0.7).
    """
    encoder = build_encoder(backbone=backbone, in_channels=in_channels, width=width,
                            weights_backbone=weights_backbone, rates=rates, aspp_rates=aspp_rates, dropout=dropout)
    decoder = Decoder(encoder.out_channels, encoder.skip_channels, num_classes, scaled(256, width))
    return AdapNetPP(encoder, decoder)


def ssma(*, num_classes: int = 19, backbone: str = "resnet50", depth_channels: int = 3, rgb_channels: int = 3,
         width: float = 1.0, weights_backbone: Literal["imagenet"] | None = None,
         rates: Literal["released", "paper"] = "released", aspp_rates: Sequence[int] = (3, 6, 12),
         dropout: float = 0.7, eta_aspp: int = 16, eta_skip: int = 6) -> SSMA:
    """SSMA (RGB + depth); keyword arguments as :func:`adapnet_pp`, per encoder (the RGB encoder is built first,
    then the depth encoder, the fusion and the decoder).

    Args (keyword-only):
        depth_channels: channels of the depth input (3: JET or HHA; 1: raw depth).
        rgb_channels: channels of the RGB input.
        eta_aspp, eta_skip: SSMA bottleneck reductions at the eASPP (16) and at the skips (6).
    """
    common = dict(backbone=backbone, width=width, weights_backbone=weights_backbone, rates=rates,
                  aspp_rates=aspp_rates, dropout=dropout)
    rgb = build_encoder(in_channels=rgb_channels, **common)
    depth = build_encoder(in_channels=depth_channels, **common)
    fusion = SSMAFusion(rgb.out_channels, rgb.skip_channels, eta_aspp, eta_skip)
    decoder = Decoder(rgb.out_channels, rgb.skip_channels, num_classes, scaled(256, width), gated=True)
    return SSMA(rgb, depth, fusion, decoder)
