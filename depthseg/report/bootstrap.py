"""Paired bootstrap over drives: the difference of two models' fixed-list mIoU with a percentile interval.

Frames of one drive are correlated (the same street, light and traffic), so the resampled unit is the drive: each
resample draws the scored drives with replacement, the same draw for both models and every seed, re-accumulates
each run's confusion matrix from its per-drive matrices (``metrics.json`` ``per_drive``) and recomputes the
fixed-list mIoU (:func:`depthseg.segmentation.metrics.fixed_list_scores`) of both; with several seed pairs it also
draws the pairs with replacement. The class list stays the whole split's; a class whose union is empty in a
resample is left out of that resample's mean.

A run is one evaluation's ``per_drive`` dict, ``{drive: {"all": [[int]], "upper": [[int]], "lower": [[int]]}}``;
a model's runs are keyed by seed tag (``None`` for an untagged run). All values are fractions 0..1.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from depthseg.errors import DepthsegError

# metric -> the per-drive matrix it is scored on; all three are fixed-list mIoUs
METRICS = {"miou": "all", "miou_upper": "upper", "miou_lower": "lower"}
TITLES = {"miou": "mIoU", "miou_upper": "upper mIoU", "miou_lower": "lower mIoU"}

Run = Mapping[str, Mapping[str, Sequence]]


def pair_runs(a_runs: Mapping[str | None, Run], b_runs: Mapping[str | None, Run],
              names: tuple[str, str] = ("a", "b")) -> list[tuple[str | None, str | None]]:
    """The seed pairs ``(tag of a, tag of b)``: runs of the same seed tag; or one untagged run paired with each
    of the other model's runs.

    Raises:
        DepthsegError: the runs cannot be paired (other seed tags on the two sides).
    """
    if not a_runs or not b_runs:
        raise DepthsegError(f"`{names[0] if not a_runs else names[1]}` has no run to pair")
    a_tags, b_tags = list(a_runs), list(b_runs)
    if set(a_tags) == set(b_tags):
        return [(t, t) for t in sorted(a_tags, key=str)]
    if a_tags == [None]:
        return [(None, t) for t in sorted(b_tags, key=str)]
    if b_tags == [None]:
        return [(t, None) for t in sorted(a_tags, key=str)]

    def tags(ts):
        return ", ".join("untagged" if t is None else f"@{t}" for t in sorted(ts, key=str))
    raise DepthsegError(f"cannot pair the runs of `{names[0]}` ({tags(a_tags)}) with those of `{names[1]}` "
                        f"({tags(b_tags)}): give both models the same seed tags, or one of them a single untagged run")


def _counts(run: Run, drives: Sequence[str], region: str, classes: Sequence[int], who: str) -> np.ndarray:
    """``[D, 3, K]``: per drive, true positives, ground-truth and predicted pixels of the listed classes."""
    out = np.empty((len(drives), 3, len(classes)), np.float64)
    for d, drive in enumerate(drives):
        if region not in run[drive]:
            raise DepthsegError(f"{who}: drive {drive} has no {region!r} confusion matrix (no regions scored)")
        cm = np.asarray(run[drive][region], np.int64)
        if cm.ndim != 2 or cm.shape[0] != cm.shape[1] or max(classes, default=0) >= cm.shape[0]:
            raise DepthsegError(f"{who}: drive {drive}: confusion matrix of shape {cm.shape} for classes "
                                f"{list(classes)}")
        out[d] = np.diag(cm)[classes], cm.sum(axis=1)[classes], cm.sum(axis=0)[classes]
    return out


def _miou(counts: np.ndarray) -> np.ndarray:
    """Fixed-list mIoU of ``[..., 3, K]`` counts (NaN where no class has a union)."""
    tp, gt, pred = counts[..., 0, :], counts[..., 1, :], counts[..., 2, :]
    union = gt + pred - tp
    valid = union > 0
    iou_sum = np.where(valid, tp / np.where(valid, union, 1), 0).sum(axis=-1)
    n = valid.sum(axis=-1)
    return np.where(n > 0, iou_sum / np.maximum(n, 1), np.nan)


def resampled_miou(run: Run, metric: str, classes: Sequence[int], weights: np.ndarray) -> np.ndarray:
    """A run's fixed-list mIoU re-accumulated from its drives for each row of drive weights.

    Args:
        run: one evaluation's ``per_drive``.
        metric: ``"miou"``, ``"miou_upper"`` or ``"miou_lower"``.
        classes: the fixed class list (train ids).
        weights: ``[R, D]`` how often each drive (in sorted order) is drawn; a row of ones is the whole split.

    Returns:
        ``[R]`` mIoU of ``sum_d weights[r, d] * confusion_d`` over the listed classes with a union (NaN: none).
    """
    counts = _counts(run, sorted(run), METRICS[metric], sorted(int(c) for c in classes), "run")
    w = np.asarray(weights, np.float64)
    return _miou((w @ counts.reshape(len(counts), -1)).reshape(len(w), 3, -1))


def _number(v: float) -> float | None:
    return None if not np.isfinite(v) else float(v) + 0.0  # + 0.0: no "-0.00" in a verdict


def paired_difference(a_runs: Mapping[str | None, Run], b_runs: Mapping[str | None, Run], metric: str,
                      classes: Sequence[int], n_resamples: int = 1000, seed: int = 0, level: float = 0.95,
                      names: tuple[str, str] = ("a", "b")) -> dict:
    """Fixed-list mIoU of ``a`` minus that of ``b``, with a paired percentile-bootstrap interval over drives.

    Args:
        a_runs, b_runs: each model's runs, ``{seed tag | None: per_drive}`` (see the module docstring); paired by
            :func:`pair_runs`. Every run must hold the same drives.
        metric: ``"miou"``, ``"miou_upper"`` or ``"miou_lower"`` (the fixed-list mIoU of the whole image, the upper,
            the lower scene).
        classes: the fixed class list (train ids) of that region on the whole split.
        n_resamples: bootstrap resamples.
        seed: seed of the numpy Generator that draws them (same seed, same draws).
        level: coverage of the interval.
        names: the models' names, recorded as ``a`` and ``b``.

    Returns:
        ``{"a", "b", "metric", "diff", "lo", "hi", "n_drives", "n_seeds", "n_resamples", "level", "pairs"}``:
        ``diff`` the mean over the seed pairs of ``score_a - score_b`` on all drives, ``[lo, hi]`` the interval
        (fractions; None where undefined), ``n_seeds`` the number of seed pairs, ``pairs`` their tags.

    Raises:
        DepthsegError: an unknown metric, runs that cannot be paired, or runs of other drives.
    """
    if metric not in METRICS:
        raise DepthsegError(f"bootstrap metric {metric!r}: not one of {', '.join(METRICS)}")
    if n_resamples < 1 or not 0 < level < 1:
        raise DepthsegError(f"bootstrap: need at least one resample and a level in (0, 1), got {n_resamples} and "
                            f"{level}")
    pairs = pair_runs(a_runs, b_runs, names)
    first_tag = next(iter(a_runs))
    drives = sorted(a_runs[first_tag])
    if not drives:
        raise DepthsegError(f"`{names[0]}`: no drive in its per-drive confusions")
    for name, runs in zip(names, (a_runs, b_runs)):
        for tag, run in runs.items():
            if sorted(run) != drives:
                only = sorted(set(run) ^ set(drives))
                raise DepthsegError(f"`{name}`{'' if tag is None else '@' + str(tag)}: other drives than "
                                    f"`{names[0]}`{'' if first_tag is None else '@' + str(first_tag)} "
                                    f"({len(run)} vs {len(drives)}; in one only: {', '.join(only[:3])}); compare "
                                    f"evaluations of one split")
    region, classes = METRICS[metric], sorted(int(c) for c in classes)

    def who(name, tag):
        return f"`{name}`" + ("" if tag is None else f"@{tag}")
    counts = {}
    for name, runs in zip(names, (a_runs, b_runs)):
        for tag in runs:
            counts[name, tag] = _counts(runs[tag], drives, region, classes, who(name, tag))
    A = np.stack([counts[names[0], ta] for ta, _ in pairs])   # [P, D, 3, K]
    B = np.stack([counts[names[1], tb] for _, tb in pairs])
    P, D = A.shape[:2]
    diff = float(np.mean(_miou(A.sum(axis=1)) - _miou(B.sum(axis=1))))

    rng = np.random.default_rng(seed)
    w = rng.multinomial(D, np.full(D, 1 / D), size=n_resamples).astype(np.float64)   # [R, D] draws of each drive

    def scores(X: np.ndarray) -> np.ndarray:  # [R, P]; one product re-accumulates every run for every resample
        return _miou((w @ X.transpose(1, 0, 2, 3).reshape(D, -1)).reshape(n_resamples, P, 3, -1))
    d = scores(A) - scores(B)                                                        # [R, P]
    if P > 1:
        v = rng.multinomial(P, np.full(P, 1 / P), size=n_resamples)                  # [R, P] draws of each pair
        d = np.where(v > 0, d, 0.0)  # a NaN of an undrawn pair does not count
        d = (v * d).sum(axis=1) / P
    else:
        d = d[:, 0]
    d = d[np.isfinite(d)]
    alpha = (1 - level) / 2
    lo, hi = np.quantile(d, [alpha, 1 - alpha]) if d.size else (np.nan, np.nan)
    return {"a": names[0], "b": names[1], "metric": metric, "diff": _number(diff), "lo": _number(lo),
            "hi": _number(hi), "n_drives": D, "n_seeds": P, "n_resamples": int(n_resamples), "level": float(level),
            "pairs": [[ta, tb] for ta, tb in pairs]}


def verdict(comparison: dict, unit: str | None = None) -> str:
    """The sentence a comparison supports, e.g. "`ssma_scadc` - `adapnet_rgb`: +1.23 mIoU [-0.40, +2.81] (95 %
    bootstrap over 8 drives): not separable from zero" ("`ssma_scadc` is higher" when the interval lies above
    zero, "lower" below); values in percentage points.

    Args:
        comparison: a :func:`paired_difference` result.
        unit: the score's name in the sentence (default: the metric's, ``mIoU``, ``upper mIoU``, ``lower mIoU``).
    """
    c = comparison
    unit = unit or TITLES.get(c["metric"], c["metric"])
    head = f"`{c['a']}` - `{c['b']}`"
    if c["diff"] is None:
        return f"{head}: no {unit} to compare"
    over = f"{c['n_drives']} drive{'s' if c['n_drives'] != 1 else ''}"
    if c["n_seeds"] > 1:
        over += f" and {c['n_seeds']} seed pairs"
    value = f"{100 * c['diff']:+.2f} {unit}"
    if c["lo"] is None or c["hi"] is None:
        return f"{head}: {value} (no interval)"
    text = (f"{head}: {value} [{100 * c['lo']:+.2f}, {100 * c['hi']:+.2f}] ({100 * c['level']:g} % bootstrap "
            f"over {over})")
    if c["lo"] > 0:
        return f"{text}: `{c['a']}` is higher"
    if c["hi"] < 0:
        return f"{text}: `{c['a']}` is lower"
    return f"{text}: not separable from zero"
