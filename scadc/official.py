"""Loading the official SCADC release (choyingw/SCADC-DepthCompletion, ``latest_net_SCADCNet.pth``).

The released file is a plain state_dict of 164 tensors in the official module names (``sa1.0.sparse_conv.conv``,
``hg_0.conv1.0.0``, ``classif1.4``, ...). :func:`convert_official_state_dict` renames them to this package's
modules; :func:`load_official_checkpoint` builds the released architecture and loads them strictly.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path

import torch

from scadc.model import SCADC, SCADCConfig, build_scadc

# (official pattern, our replacement), applied to the first that matches; every key must match one.
_RULES: tuple[tuple[re.Pattern[str], str], ...] = tuple((re.compile(p), r) for p, r in (
    (r"^sa1\.([01])\.sparse_conv\.(conv\.weight|bias)$", r"apc.layers.\1.\2"),
    (r"^sa2\.0\.sparse_conv\.(conv\.weight|bias)$", r"apc.layers.2.\1"),
    (r"^sa2\.1\.sparse_conv\.(conv\.weight|bias)$", r"apc.layers.3.\1"),
    (r"^conv([12])\.0\.([01])\.(.+)$", r"stem.conv\1.\2.\3"),
    (r"^hg_(\d+)\.conv1\.0\.([01])\.(.+)$", r"hourglasses.\1.down1.\2.\3"),
    (r"^hg_(\d+)\.conv2\.([01])\.(.+)$", r"hourglasses.\1.pre.\2.\3"),
    (r"^hg_(\d+)\.conv3\.0\.([01])\.(.+)$", r"hourglasses.\1.down2.\2.\3"),
    (r"^hg_(\d+)\.conv4\.0\.([01])\.(.+)$", r"hourglasses.\1.mid.\2.\3"),
    (r"^hg_(\d+)\.conv5\.([01])\.(.+)$", r"hourglasses.\1.up1.\2.\3"),
    (r"^hg_(\d+)\.conv6\.([01])\.(.+)$", r"hourglasses.\1.up2.\2.\3"),
    (r"^classif(\d)\.0\.([01])\.(.+)$", r"heads.{k}.0.\2.\3"),
    (r"^classif(\d)\.([234])\.(weight|bias)$", r"heads.{k}.{j}.\3"),
))


def _rename(key: str) -> str:
    for pattern, repl in _RULES:
        m = pattern.match(key)
        if m is None:
            continue
        if key.startswith("classif"):
            k = int(m.group(1)) - 1
            j = int(m.group(2)) - 1 if repl.startswith("heads.{k}.{j}") else None
            repl = repl.replace("{k}", str(k)).replace("{j}", str(j))
        return pattern.sub(repl, key)
    raise KeyError(key)


def convert_official_state_dict(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Rename an official SCADC state_dict to :class:`scadc.SCADC`'s keys (a ``module.`` prefix is dropped).

    Raises:
        KeyError: a key the official network does not have (the message names it).
    """
    out: dict[str, torch.Tensor] = {}
    for key, value in state.items():
        key = key.removeprefix("module.")
        try:
            out[_rename(key)] = value
        except KeyError:
            raise KeyError(f"not an official SCADC key: {key!r}") from None
    return out


def load_official_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> SCADC:
    """The released architecture with an official state_dict loaded strictly, in eval mode.

    Args:
        path: a file holding an official SCADC state_dict (read with ``weights_only=True``).

    Raises:
        ValueError: the file is not an official SCADC state_dict (names the file and the first bad key).
    """
    state = torch.load(path, map_location=map_location, weights_only=True)
    if not isinstance(state, Mapping):
        raise ValueError(f"{path}: not a state_dict (a {type(state).__name__})")
    try:
        converted = convert_official_state_dict(state)
    except KeyError as e:
        raise ValueError(f"{path}: {e.args[0]}") from None
    model = build_scadc(SCADCConfig())
    try:
        model.load_state_dict(converted, strict=True)
    except RuntimeError as e:
        first = str(e).strip().splitlines()[:2]
        raise ValueError(f"{path}: does not match the released SCADC network ({' '.join(first)})") from None
    return model.eval()
