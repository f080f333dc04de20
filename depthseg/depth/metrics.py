"""Depth metrics on torch tensors, per image: the one implementation for ``evaluate-depth`` (CPU) and for
in-training validation (any device; :class:`depthseg.depth.val_metric.DepthErrorMetric` wraps it as a
torchmetrics ``Metric``).

Conventions (which ground truth is valid, which units):

* **KITTI** (the depth-completion devkit): every ground-truth pixel ``gt > 0``, no cap; ``rmse_mm``, ``mae_mm``,
  ``irmse_per_km``, ``imae_per_km``.
* **SSDC** (Ma et al.'s evaluation code): as KITTI, but ``gt > 0.1 m``. The 0.1 m threshold is SSDC's, not the
  benchmark's.
* **SCADC** (its released evaluation): ``0 < gt <= 50 m``; ``rmse_m``, ``mae_m``, ``irmse_per_m``, ``imae_per_m``.

Holes (pixels without an estimate), ``holes=``:

* ``"devkit"`` (the KITTI way, the default): the map is first filled as the KITTI **depth** devkit fills it
  (:func:`depthseg.depth.devkit.fill_depth`), then **every** valid ground-truth pixel is scored. A pixel that the
  fill leaves empty is scored as the devkit scores it, with its invalid marker -1 m (an error of g + 1 m, an inverse
  error of 1/g + 1 per metre), a miss for the deltas; SILog, whose logarithm the devkit cannot take there (NaN),
  leaves those pixels out (``n_unfilled_px`` counts them).
* ``"estimated"``: the errors are over the valid ground-truth pixels that have an estimate only. This rewards
  abstaining (a map that keeps only its best pixels scores better), so read it with ``completeness``.

Metrics (all conventions): the four length / inverse-length errors above;
``abs_rel`` = mean(|e| / g); ``sq_rel_devkit`` = mean(e^2 / g^2) (the depth devkit's "squared relative error");
``sq_rel_eigen_m`` = mean(e^2 / g) in metres (Eigen et al.'s "Sq Rel", as monodepth-style code computes it);
``silog`` = 100 * sqrt(mean(d^2) - mean(d)^2) with d = ln g - ln p (the depth benchmark's SILog, in its unit
log(m) * 100); ``delta1/2/3`` = share with max(p/g, g/p) < 1.25, 1.25^2, 1.25^3; ``completeness`` = share of valid
gt pixels that the map itself estimates (before any fill), ``completeness_delta1`` = share of valid gt pixels with
an own estimate within 1.25 of the truth. Counts: ``n_valid_px`` (valid gt pixels), ``n_scored_px`` (pixels the
errors are over), ``n_unfilled_px`` (``devkit``: pixels still empty after the fill).
Errors are e = p - g. Values are NaN where no pixel is scored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from depthseg.depth.devkit import fill_depth

HOLES = ("devkit", "estimated")
DEVKIT_INVALID_M = -1.0  # what the devkits' readers store for a pixel without a value


@dataclass(frozen=True)
class Convention:
    """Which ground truth is valid and in what units errors are given.

    Attributes:
        name: ``"kitti"``, ``"ssdc"`` or ``"scadc"``.
        min_depth: gt must be greater than this, metres.
        max_depth: gt must be at most this, metres (inf = no cap).
        length_scale: metres -> reported length unit (1000 for mm).
        length_unit: suffix of rmse/mae (``"mm"`` or ``"m"``).
        inverse_scale: 1/m -> reported inverse unit (1000 for 1/km).
        inverse_unit: suffix of irmse/imae (``"per_km"`` or ``"per_m"``).
    """

    name: str
    min_depth: float
    max_depth: float
    length_scale: float
    length_unit: str
    inverse_scale: float
    inverse_unit: str

    def valid(self, gt: torch.Tensor) -> torch.Tensor:
        """Bool tensor: pixels whose ground truth this convention scores."""
        return (gt > self.min_depth) & (gt <= self.max_depth)

    def metric_names(self) -> tuple[str, ...]:
        """The error metrics :func:`depth_errors` returns (besides the counts and the completeness)."""
        return (f"rmse_{self.length_unit}", f"mae_{self.length_unit}", f"irmse_{self.inverse_unit}",
                f"imae_{self.inverse_unit}", "abs_rel", "sq_rel_devkit", "sq_rel_eigen_m", "silog",
                "delta1", "delta2", "delta3")


KITTI = Convention("kitti", 0.0, math.inf, 1000.0, "mm", 1000.0, "per_km")
SSDC = Convention("ssdc", 0.1, math.inf, 1000.0, "mm", 1000.0, "per_km")
SCADC = Convention("scadc", 0.0, 50.0, 1.0, "m", 1.0, "per_m")
CONVENTIONS = {c.name: c for c in (KITTI, SSDC, SCADC)}
COUNTS = ("n_valid_px", "n_scored_px", "n_unfilled_px")
COMPLETENESS = ("completeness", "completeness_delta1")


def convention_of(convention: Convention | str) -> Convention:
    """A :class:`Convention` or its name."""
    if isinstance(convention, Convention):
        return convention
    if convention not in CONVENTIONS:
        raise ValueError(f"unknown convention {convention!r}; valid: {', '.join(CONVENTIONS)}")
    return CONVENTIONS[convention]


def _as_tensor(x: torch.Tensor | np.ndarray) -> torch.Tensor:
    return x if isinstance(x, torch.Tensor) else torch.from_numpy(np.asarray(x))


def _work_dtype(device: torch.device) -> torch.dtype:
    return torch.float32 if device.type == "mps" else torch.float64  # MPS has no float64


# Per-pixel terms whose sums over an image's scored pixels give every metric (one reduction for all of them).
_TERMS = ("valid", "scored", "unfilled", "own", "own_close", "log", "e2", "abs_e", "ie2", "abs_ie", "abs_rel",
          "rel2", "e2_g", "d", "d2", "delta1", "delta2", "delta3")


def _pixel_terms(pred: torch.Tensor, gt: torch.Tensor, c: Convention, holes: str) -> torch.Tensor:
    """``[..., len(_TERMS), H * W]``: each pixel's contribution to the sums (0 where it is not scored)."""
    out = torch.empty((*pred.shape[:-2], len(_TERMS), *pred.shape[-2:]), dtype=pred.dtype, device=pred.device)
    col = dict(zip(_TERMS, out.unbind(-3), strict=True))
    own = torch.isfinite(pred) & (pred > 0)  # the map's own estimates
    valid = c.valid(gt)
    if holes == "devkit":
        filled = fill_depth(pred)
        has = filled > 0
        scored = valid
        p = torch.where(has, filled, DEVKIT_INVALID_M)
    else:
        has, scored, p = own, valid & own, pred
    g = torch.where(valid, gt, 1.0)
    p = torch.where(scored, p, g)  # an unscored pixel has no error
    err = torch.sub(p, g)
    torch.abs(err, out=col["abs_e"])
    torch.mul(err, err, out=col["e2"])
    inv_err = p.reciprocal().sub_(g.reciprocal())
    torch.mul(inv_err, inv_err, out=col["ie2"])
    torch.abs(inv_err, out=col["abs_ie"])
    torch.div(col["abs_e"], g, out=col["abs_rel"])
    torch.mul(col["abs_rel"], col["abs_rel"], out=col["rel2"])
    torch.div(col["e2"], g, out=col["e2_g"])
    log_ok = scored & has  # the devkit's log of its -1 marker would be NaN: SILog leaves such pixels out
    torch.where(log_ok, g.log() - torch.where(log_ok, p, 1.0).log(), torch.zeros((), dtype=p.dtype, device=p.device),
                out=col["d"])
    torch.mul(col["d"], col["d"], out=col["d2"])
    ratio = torch.maximum(p / g, g / p)
    own_p = torch.where(own, pred, 1.0)
    own_ok = valid & own
    good = scored & has  # a pixel without a value misses every delta
    flags = {"valid": valid, "scored": scored, "unfilled": scored & ~has, "own": own_ok,
             "own_close": own_ok & (torch.maximum(own_p / g, g / own_p) < 1.25), "log": log_ok,
             "delta1": good & (ratio < 1.25), "delta2": good & (ratio < 1.25**2), "delta3": good & (ratio < 1.25**3)}
    for name, f in flags.items():
        col[name].copy_(f)
    return out.flatten(-2)


def depth_errors(pred: torch.Tensor | np.ndarray, gt: torch.Tensor | np.ndarray,
                 mask: torch.Tensor | np.ndarray | None = None, convention: Convention | str = KITTI,
                 holes: str = "devkit") -> dict[str, torch.Tensor]:
    """Depth metrics of each image (see the module doc for every key).

    Args:
        pred: ``[..., H, W]`` estimated depth, metres, <= 0 or NaN = unknown (e.g. ``[B, 1, H, W]`` network output).
        gt: ``[..., H, W]`` ground truth, metres, 0 = none.
        mask: optional bool tensor restricting the pixels scored; it broadcasts with ``pred`` and ``gt``, e.g.
            ``[B, R, H, W]`` region masks against ``[B, 1, H, W]`` maps score R regions of each image at once.
        convention: :data:`KITTI`, :data:`SSDC`, :data:`SCADC` or one of their names.
        holes: ``"devkit"`` (fill as the depth devkit does, score every valid gt pixel) or ``"estimated"``
            (errors over the pixels with an estimate only).

    Returns:
        ``{name: tensor}`` over the broadcast leading shape (``[B, 1]`` for ``[B, 1, H, W]`` inputs, ``[B, R]`` with
        ``[B, R, H, W]`` masks); the metrics float64 (float32 on MPS), NaN where undefined; the ``n_*_px`` counts
        int64. On the inputs' device.
    """
    if holes not in HOLES:
        raise ValueError(f"unknown holes mode {holes!r}; valid: {', '.join(HOLES)}")
    c = convention_of(convention)
    pred = _as_tensor(pred)
    dt = _work_dtype(pred.device)
    pred = pred.to(dt)
    gt = torch.nan_to_num(_as_tensor(gt).to(pred.device, dt), nan=0.0)
    if pred.shape[-2:] != gt.shape[-2:]:
        raise ValueError(f"pred {tuple(pred.shape)} and gt {tuple(gt.shape)} differ in size")
    pred, gt = torch.broadcast_tensors(pred, gt)
    terms = _pixel_terms(pred, gt, c, holes)  # [..., K, HW]
    if mask is None:
        sums = terms.sum(-1)
    else:
        m = _as_tensor(mask).to(pred.device)
        if m.shape[-2:] != pred.shape[-2:]:
            raise ValueError(f"mask {tuple(m.shape)} and pred {tuple(pred.shape)} differ in size")
        sums = torch.einsum("...p,...kp->...k", m.flatten(-2).to(dt), terms)
    t = dict(zip(_TERMS, sums.unbind(-1), strict=True))
    n = t["scored"]
    mean_d = t["d"] / t["log"]
    out = {
        "n_valid_px": t["valid"].round().to(torch.int64),
        "n_scored_px": n.round().to(torch.int64),
        "n_unfilled_px": t["unfilled"].round().to(torch.int64),
        f"rmse_{c.length_unit}": torch.sqrt(t["e2"] / n) * c.length_scale,
        f"mae_{c.length_unit}": t["abs_e"] / n * c.length_scale,
        f"irmse_{c.inverse_unit}": torch.sqrt(t["ie2"] / n) * c.inverse_scale,
        f"imae_{c.inverse_unit}": t["abs_ie"] / n * c.inverse_scale,
        "abs_rel": t["abs_rel"] / n,
        "sq_rel_devkit": t["rel2"] / n,
        "sq_rel_eigen_m": t["e2_g"] / n,
        "silog": 100.0 * torch.sqrt((t["d2"] / t["log"] - mean_d**2).clamp(min=0)),
        "delta1": t["delta1"] / n,
        "delta2": t["delta2"] / n,
        "delta3": t["delta3"] / n,
        "completeness": t["own"] / t["valid"],
        "completeness_delta1": t["own_close"] / t["valid"],
    }
    return out

