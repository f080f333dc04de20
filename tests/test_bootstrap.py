"""The paired bootstrap over drives on hand-made per-drive confusion matrices."""

from __future__ import annotations

import time

import numpy as np
import pytest

from depthseg.errors import DepthsegError
from depthseg.report.bootstrap import pair_runs, paired_difference, resampled_miou, verdict
from depthseg.segmentation.metrics import fixed_list_scores, gt_classes

C = 19
CLASSES = [0, 1, 2, 8, 10, 13]


def _confusion(rng: np.random.Generator, accuracy: float, pixels: int = 4000) -> np.ndarray:
    """A confusion matrix over CLASSES: each class's pixels right with probability ``accuracy``, else spread."""
    cm = np.zeros((C, C), np.int64)
    for c in CLASSES:
        n = int(rng.integers(pixels // 4, pixels))
        right = rng.binomial(n, accuracy)
        cm[c, c] = right
        np.add.at(cm[c], rng.choice(CLASSES, n - right), 1)
    return cm


def _run(rng: np.random.Generator, accuracies) -> dict:
    """A per-drive dict, drive ``d{i}`` at ``accuracies[i]``; the upper / lower regions a split of it."""
    run = {}
    for i, acc in enumerate(accuracies):
        upper = _confusion(rng, acc)
        lower = _confusion(rng, acc)
        run[f"d{i}"] = {"all": (upper + lower).tolist(), "upper": upper.tolist(), "lower": lower.tolist()}
    return run


def _total(run: dict, key: str = "all") -> np.ndarray:
    return np.sum([np.asarray(v[key]) for v in run.values()], axis=0)


def test_identical_models_differ_by_zero():
    run = _run(np.random.default_rng(0), [0.7] * 6)
    c = paired_difference({None: run}, {None: run}, "miou", CLASSES, names=("a", "b"))
    assert c["diff"] == 0 and c["lo"] == 0 and c["hi"] == 0
    assert verdict(c) == ("`a` - `b`: +0.00 mIoU [+0.00, +0.00] (95 % bootstrap over 6 drives): not separable "
                          "from zero")


def test_point_difference_is_the_fixed_list_miou_difference_and_inside_the_interval():
    rng = np.random.default_rng(1)
    a = _run(rng, rng.uniform(0.5, 0.9, 8))
    b = _run(rng, rng.uniform(0.5, 0.9, 8))
    for metric, key in (("miou", "all"), ("miou_upper", "upper"), ("miou_lower", "lower")):
        c = paired_difference({None: a}, {None: b}, metric, CLASSES, names=("a", "b"))
        want = (fixed_list_scores(_total(a, key), CLASSES)["miou_fixed"]
                - fixed_list_scores(_total(b, key), CLASSES)["miou_fixed"])
        assert c["diff"] == pytest.approx(want, abs=1e-12)
        assert c["lo"] <= c["diff"] <= c["hi"] and c["lo"] < c["hi"]
        assert (c["metric"], c["n_drives"], c["n_seeds"], c["n_resamples"], c["level"]) == (metric, 8, 1, 1000, 0.95)
    assert set(c) == {"a", "b", "metric", "diff", "lo", "hi", "n_drives", "n_seeds", "n_resamples", "level",
                      "pairs"}


def test_a_model_better_on_every_drive_is_separable():
    rng = np.random.default_rng(2)
    acc = rng.uniform(0.4, 0.8, 10)
    better, worse = _run(rng, acc + 0.1), _run(rng, acc)
    c = paired_difference({None: better}, {None: worse}, "miou", CLASSES, names=("ssma", "rgb"))
    assert c["lo"] > 0
    assert verdict(c).endswith(": `ssma` is higher") and "over 10 drives" in verdict(c)
    c = paired_difference({None: worse}, {None: better}, "miou_lower", CLASSES, names=("rgb", "ssma"))
    assert c["hi"] < 0 and verdict(c).endswith(": `rgb` is lower") and " lower mIoU [" in verdict(c)


def test_resample_re_accumulates_the_drawn_drives():
    """Two drives: the draw {d0, d0} scores 2 x d0's confusion; {d0, d0, d1} scores 2 x d0 + d1."""
    rng = np.random.default_rng(3)
    run = _run(rng, [0.9, 0.3])
    d0, d1 = np.asarray(run["d0"]["all"]), np.asarray(run["d1"]["all"])
    got = resampled_miou(run, "miou", CLASSES, np.array([[2, 0], [2, 1], [1, 1], [0, 2]]))
    want = [fixed_list_scores(cm, CLASSES)["miou_fixed"] for cm in (2 * d0, 2 * d0 + d1, d0 + d1, 2 * d1)]
    assert got == pytest.approx(want, abs=1e-12)
    assert got[0] != pytest.approx(got[2])
    # a class of the list with no union in a resample is left out of that resample's mean
    only_d0 = {"d0": {"all": np.diag([5, 0, 0] + [0] * 16).tolist()},
               "d1": {"all": np.diag([0, 3, 0] + [0] * 16).tolist()}}
    assert resampled_miou(only_d0, "miou", [0, 1], np.array([[2, 0], [1, 1]])).tolist() == [1.0, 1.0]


def test_seed_runs_are_paired_by_tag():
    rng = np.random.default_rng(4)
    a = {s: _run(rng, [0.8] * 5) for s in ("0", "1", "2")}
    b = {s: _run(rng, [0.6] * 5) for s in ("2", "0", "1")}
    assert pair_runs(a, b) == [("0", "0"), ("1", "1"), ("2", "2")]
    c = paired_difference(a, b, "miou", CLASSES)
    want = np.mean([fixed_list_scores(_total(a[s]), CLASSES)["miou_fixed"]
                    - fixed_list_scores(_total(b[s]), CLASSES)["miou_fixed"] for s in ("0", "1", "2")])
    assert c["diff"] == pytest.approx(want, abs=1e-12) and c["n_seeds"] == 3 and c["lo"] > 0
    assert "over 5 drives and 3 seed pairs" in verdict(c)
    # one untagged run is paired with each of the other side's runs
    one = {None: b["0"]}
    assert pair_runs(a, one) == [("0", None), ("1", None), ("2", None)]
    assert pair_runs(one, a) == [(None, "0"), (None, "1"), (None, "2")]
    assert paired_difference(a, one, "miou", CLASSES)["n_seeds"] == 3
    with pytest.raises(DepthsegError, match=r"cannot pair the runs of `a` \(@0, @1, @2\) with those of `b` "
                                            r"\(@0, @1\)"):
        paired_difference(a, {"0": b["0"], "1": b["1"]}, "miou", CLASSES)
    with pytest.raises(DepthsegError, match="cannot pair"):
        pair_runs({"0": a["0"]}, {"1": b["1"]})


def test_same_seed_same_interval():
    rng = np.random.default_rng(5)
    a, b = _run(rng, rng.uniform(0.5, 0.8, 7)), _run(rng, rng.uniform(0.5, 0.8, 7))
    first = paired_difference({None: a}, {None: b}, "miou", CLASSES, seed=7)
    assert paired_difference({None: a}, {None: b}, "miou", CLASSES, seed=7) == first
    other = paired_difference({None: a}, {None: b}, "miou", CLASSES, seed=8)
    assert other["diff"] == first["diff"] and (other["lo"], other["hi"]) != (first["lo"], first["hi"])
    wide = paired_difference({None: a}, {None: b}, "miou", CLASSES, seed=7, level=0.99)
    assert wide["lo"] <= first["lo"] and wide["hi"] >= first["hi"]


def test_other_drives_and_bad_arguments_are_errors():
    rng = np.random.default_rng(6)
    a, b = _run(rng, [0.7] * 3), _run(rng, [0.7] * 4)
    with pytest.raises(DepthsegError, match="other drives"):
        paired_difference({None: a}, {None: b}, "miou", CLASSES)
    with pytest.raises(DepthsegError, match="not one of miou, miou_upper, miou_lower"):
        paired_difference({None: a}, {None: a}, "upper_miou", CLASSES)
    no_regions = {d: {"all": v["all"]} for d, v in a.items()}
    with pytest.raises(DepthsegError, match="no 'upper' confusion"):
        paired_difference({None: no_regions}, {None: no_regions}, "miou_upper", CLASSES)


def test_fast_enough():
    rng = np.random.default_rng(7)
    a = {s: _run(rng, rng.uniform(0.5, 0.9, 10)) for s in "012"}
    b = {s: _run(rng, rng.uniform(0.5, 0.9, 10)) for s in "012"}
    classes = gt_classes(_total(a["0"]))
    start = time.perf_counter()
    paired_difference(a, b, "miou", classes, n_resamples=1000)
    assert time.perf_counter() - start < 1.0
