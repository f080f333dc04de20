"""Segmentation scores on hand-made predictions with hand-computed answers."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from depthseg.errors import DepthsegError
from depthseg.geometry.regions import upper_scene_mask
from depthseg.segmentation.evaluate import EvalFrame, evaluate_predictions, format_table
from depthseg.segmentation.metrics import SegMetrics, fixed_list_scores, gt_classes, scores_from_confusion

NAMES = ("a", "b", "c", "d")
# class d (3) is in neither ground truth nor (a scored) prediction; the 255 pixel is predicted as d but ignored
LABEL = np.array([[0, 0, 1, 255],
                  [0, 1, 1, 2]], np.uint8)
PRED = np.array([[0, 1, 1, 3],
                 [0, 1, 2, 2]], np.uint8)
UPPER = np.array([[True] * 4, [False] * 4])


def test_hand_made_prediction_whole_image():
    r = evaluate_predictions([EvalFrame("f0", PRED, LABEL)], num_classes=4, class_names=NAMES)
    assert r["iou"]["a"] == pytest.approx(2 / 3)   # TP 2, FN 1, FP 0
    assert r["iou"]["b"] == pytest.approx(2 / 4)   # TP 2, FN 1, FP 1
    assert r["iou"]["c"] == pytest.approx(1 / 2)   # TP 1, FN 0, FP 1
    assert r["iou"]["d"] is None and r["excluded"] == ["d"]
    assert r["miou"] == pytest.approx((2 / 3 + 1 / 2 + 1 / 2) / 3)
    assert r["pixel_accuracy"] == pytest.approx(5 / 7)
    assert r["pixels"] == 7
    assert r["confusion"] == [[2, 1, 0, 0], [0, 2, 1, 0], [0, 0, 1, 0], [0, 0, 0, 0]]
    assert r["regions"] is None and r["frames"] == ["f0"]


def test_hand_made_prediction_regions():
    r = evaluate_predictions([EvalFrame("f0", PRED, LABEL, UPPER)], num_classes=4, class_names=NAMES)
    up, low = r["regions"]["upper"], r["regions"]["lower"]
    assert up["iou"] == {"a": 0.5, "b": 0.5, "c": None, "d": None}
    assert up["miou"] == pytest.approx(0.5) and up["pixel_accuracy"] == pytest.approx(2 / 3)
    assert up["miou_populated"] == pytest.approx(0.5) and up["populated"] == ["a", "b"]
    assert low["iou"] == {"a": 1.0, "b": 0.5, "c": 0.5, "d": None}
    assert low["miou"] == pytest.approx(2 / 3) and low["pixel_accuracy"] == pytest.approx(3 / 4)
    assert (np.array(up["confusion"]) + np.array(low["confusion"])).tolist() == r["confusion"]
    table = format_table(r)
    assert "66.7" in table and "excluded" in table


def test_populated_mean_drops_rare_classes():
    cm = np.zeros((3, 3), np.int64)
    cm[0, 0] = 990
    cm[1, 1] = 11   # 11 / 1006 pixels >= 1 %
    cm[2, 0] = 5    # 5 / 1006 < 1 %, and always wrong
    r = scores_from_confusion(cm, ("a", "b", "c"), populated_fraction=0.01)
    assert r["populated"] == ["a", "b"]
    assert r["iou"]["c"] == 0.0
    assert r["miou"] == pytest.approx((990 / 995 + 1 + 0) / 3)
    assert r["miou_populated"] == pytest.approx((990 / 995 + 1) / 2)


def test_regions_split_follows_the_lidar_top_line():
    sparse = np.zeros((6, 4), np.float32)
    sparse[2, 0] = 10.0   # column 0: top return on row 2
    sparse[4, 0] = 5.0
    sparse[4, 2] = 7.0    # column 2: row 4; column 1 has none and takes the interpolated row 3; column 3 row 4
    upper = upper_scene_mask(sparse)
    assert upper.sum(axis=0).tolist() == [2, 3, 4, 4]
    label = np.zeros((6, 4), np.uint8)
    label[:3] = 10       # "sky" in rows 0..2
    pred = np.zeros((6, 4), np.uint8)
    r = evaluate_predictions([EvalFrame("f", pred, label, upper)])
    up, low = r["regions"]["upper"], r["regions"]["lower"]
    assert up["pixels"] == 13 and low["pixels"] == 11
    # the top-return row itself is lower scene: column 0's row 2 is sky, in the lower region
    assert up["confusion"][10][0] == 2 + 3 + 3 + 3 and low["confusion"][10][0] == 1
    assert up["iou"]["road"] == pytest.approx(2 / 13) and low["iou"]["road"] == pytest.approx(10 / 11)


def test_metric_api_logits_flat_compute_and_merge():
    torch.manual_seed(0)
    logits = torch.randn(2, 4, 5, 6)
    target = torch.randint(0, 4, (2, 5, 6))
    target[0, 0, 0] = 255
    upper = torch.zeros(2, 5, 6, dtype=torch.bool)
    upper[:, :2] = True
    whole = SegMetrics(num_classes=4)
    whole.update(logits, target, upper)
    out = whole.compute()
    assert set(out) == {"miou", "pixel_accuracy", "upper_miou", "upper_miou_populated", "upper_pixel_accuracy",
                        "lower_miou", "lower_miou_populated", "lower_pixel_accuracy"}
    assert all(v.ndim == 0 for v in out.values())
    # two ranks' halves summed (what the DDP reduction does) give the same matrix
    a, b = SegMetrics(num_classes=4), SegMetrics(num_classes=4)
    a.update(logits[:1], target[:1], upper[:1])
    b.update(logits[1:], target[1:], upper[1:])
    a.merge_state(b)
    assert torch.equal(a.confusion, whole.confusion) and torch.equal(a.confusion_upper, whole.confusion_upper)
    assert a.summary()["miou"] == pytest.approx(float(out["miou"]))
    whole.reset()
    assert int(whole.confusion.sum()) == 0 and whole.summary()["miou"] is None


def test_bad_inputs_are_errors():
    m = SegMetrics(num_classes=4)
    with pytest.raises(ValueError, match="outside"):
        m.update(torch.zeros(1, 2, 2, dtype=torch.long), torch.full((1, 2, 2), 7))
    with pytest.raises(DepthsegError, match="differ"):
        evaluate_predictions([EvalFrame("x", PRED, LABEL[:1])], num_classes=4, class_names=NAMES)
    with pytest.raises(DepthsegError, match="with an upper-scene mask"):
        evaluate_predictions([EvalFrame("x", PRED, LABEL, UPPER), EvalFrame("y", PRED, LABEL)], num_classes=4,
                             class_names=NAMES)


def _scene(rng: np.random.Generator, h: int = 12, w: int = 16) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Label (sky 10 on top, building 2, road 0 below, a car 13), a prediction with 10 % errors among those
    classes, an upper mask (the top 5/12)."""
    label = np.zeros((h, w), np.uint8)
    label[: h // 4] = 10
    label[h // 4: h // 2] = 2
    label[2 * h // 3:, : w // 4] = 13
    label[0, 0] = 255
    pred = label.copy()
    pred[0, 0] = 0
    wrong = rng.random(label.shape) < 0.1
    pred[wrong] = rng.choice([0, 2, 10, 13], int(wrong.sum()))
    upper = np.zeros(label.shape, bool)
    upper[: 5 * h // 12] = True
    return pred, label, upper


def test_a_stray_pixel_of_an_absent_class_keeps_the_fixed_list_miou():
    """The acceptance check: two predictions equal but for one road pixel set to `train` (16), absent from the
    ground truth: the fixed-list mIoU keeps its value (the road loses one pixel of 30 000), the benchmark mIoU
    gets a 0 for train, and `stray` names the class."""
    pred, label, upper = _scene(np.random.default_rng(0), 240, 320)
    stray = pred.copy()
    stray[200, 200] = 16
    assert label[200, 200] == 0 and not upper[200, 200]
    clean = evaluate_predictions([EvalFrame("f", pred, label, upper)])
    dirty = evaluate_predictions([EvalFrame("f", stray, label, upper)])
    assert clean["classes"] == dirty["classes"] == [0, 2, 10, 13]
    assert clean["class_list_names"] == ["road", "building", "sky", "car"]
    assert clean["stray"] == [] and dirty["stray"] == ["train"]
    assert "train" in dirty["excluded_fixed"] and len(dirty["excluded_fixed"]) == 15
    assert dirty["miou_fixed"] == pytest.approx(clean["miou_fixed"], abs=1e-5)
    assert dirty["miou"] == pytest.approx(4 * clean["miou"] / 5, abs=1e-5) and dirty["miou"] < clean["miou"]
    # a region's list is its own: the noise's sky pixels in the lower scene are stray there too
    assert dirty["regions"]["lower"]["stray"] == ["sky", "train"] == sorted({*clean["regions"]["lower"]["stray"],
                                                                            "train"})
    assert "train" not in dirty["regions"]["upper"]["stray"]
    table = format_table(dirty)
    assert "mIoU (fixed list)" in table and "stray" in table and "train" in table.splitlines()[-1]


def test_a_stray_pixel_outside_the_list_leaves_the_fixed_list_miou_exactly():
    """A pixel already predicted as an absent class (bus) set to another absent class (train): nothing of the listed
    classes changes, so their mean is the same to the last bit; the benchmark mean gains a 0."""
    pred, label, upper = _scene(np.random.default_rng(2))
    pred[10, 10] = pred[10, 11] = 15                  # two stray bus pixels
    stray = pred.copy()
    stray[10, 10] = 16                                # one of them now a train
    a = evaluate_predictions([EvalFrame("f", pred, label, upper)])
    b = evaluate_predictions([EvalFrame("f", stray, label, upper)])
    assert b["miou_fixed"] == a["miou_fixed"] and b["miou"] < a["miou"]
    assert a["stray"] == ["bus"] and b["stray"] == ["bus", "train"]


def test_fixed_list_scores_on_another_list():
    cm = np.array([[8, 2, 0], [1, 3, 0], [0, 1, 0]])   # class c: 0 ground truth, 1 prediction? no: row 2 is gt c
    r = fixed_list_scores(cm, [0, 1], ("a", "b", "c"))
    assert r["miou_fixed"] == pytest.approx((8 / 11 + 3 / 7) / 2)
    assert r["excluded_fixed"] == ["c"] and r["stray"] == []
    assert gt_classes(cm) == [0, 1, 2]
    # a listed class with no union here is left out; predictions of unlisted classes are stray
    r = fixed_list_scores(np.array([[5, 1, 0], [0, 0, 0], [0, 0, 0]]), [0, 2], ("a", "b", "c"))
    assert r["miou_fixed"] == pytest.approx(5 / 6) and r["stray"] == ["b"]
    with pytest.raises(ValueError, match="outside"):
        fixed_list_scores(cm, [3], ("a", "b", "c"))


def test_per_drive_confusions_sum_to_the_total_and_regions_keep_their_own_lists():
    rng = np.random.default_rng(1)
    frames = []
    for i, group in enumerate(["d1", "d0", "d1", None]):
        pred, label, upper = _scene(rng)
        frames.append(EvalFrame(f"f{i}", pred, label, upper, group))
    r = evaluate_predictions(frames)
    assert list(r["per_drive"]) == ["d0", "d1", "f3"]  # sorted; an ungrouped frame is its own group
    for key, total in (("all", r["confusion"]), ("upper", r["regions"]["upper"]["confusion"]),
                       ("lower", r["regions"]["lower"]["confusion"])):
        summed = np.sum([np.asarray(g[key]) for g in r["per_drive"].values()], axis=0)
        assert summed.tolist() == total
    one = evaluate_predictions([frames[1]])
    assert r["per_drive"]["d0"]["all"] == one["confusion"]
    # sky and building are in the upper scene only (rows 0..4), the car and the road in the lower one
    assert r["regions"]["upper"]["classes"] == [2, 10] and r["regions"]["lower"]["classes"] == [0, 2, 13]
    assert r["classes"] == [0, 2, 10, 13]
    up = r["regions"]["upper"]
    assert up["miou_fixed"] == pytest.approx(np.mean([up["iou"]["building"], up["iou"]["sky"]]))
    assert set(up["stray"]) <= {"road", "car"} and up["stray"]  # the noise predicts road / car up there
    # without masks: per_drive holds the whole image only
    plain = evaluate_predictions([EvalFrame("a", frames[0].pred, frames[0].label, None, "d0")])
    assert list(plain["per_drive"]["d0"]) == ["all"] and plain["regions"] is None
