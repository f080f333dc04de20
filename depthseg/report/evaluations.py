"""Evaluation folders as the comparison report reads them: ``NAME=DIR`` arguments, seed groups, statistics.

``NAME`` is a model name with an optional seed tag (``ssma_scadc@1``); evaluations sharing a model name form one
group, reported as mean +- standard deviation over its runs (sample standard deviation, n - 1; none for a single
run). Evaluations of other frames, or of frames with other ground-truth classes (the fixed class lists of
:func:`class_lists`), are refused.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from depthseg.errors import DepthsegError
from depthseg.segmentation.evaluate import KIND, MARKER, SegEvaluation
from depthseg.segmentation.metrics import REGION_NAMES, gt_classes

NAME_RE = re.compile(r"^(?P<model>[A-Za-z0-9_.+-]+)(@(?P<seed>[A-Za-z0-9_.-]+))?$")
REQUIRED_KEYS = ("miou", "pixel_accuracy", "iou", "regions", "confusion", "frames", "class_names")


@dataclass(frozen=True)
class Evaluation:
    """One ``evaluate-seg`` folder."""

    name: str          # as given, e.g. "ssma_scadc@1"
    model: str         # the group, e.g. "ssma_scadc"
    seed: str | None
    folder: Path
    metrics: SegEvaluation  # metrics.json


@dataclass(frozen=True)
class ModelGroup:
    """The evaluations of one model (one per seed)."""

    model: str
    runs: tuple[Evaluation, ...]

    @property
    def first(self) -> Evaluation:
        return self.runs[0]


def parse_eval_argument(text: str) -> tuple[str, str, str | None, Path]:
    """``NAME=DIR`` -> ``(name, model, seed, folder)``."""
    name, sep, folder = text.partition("=")
    match = NAME_RE.match(name)
    if not sep or not folder or match is None:
        raise DepthsegError(f"--eval {text!r}: expected NAME=DIR with NAME made of letters, digits, '_', '-', '.', "
                            f"'+' and an optional @SEED (e.g. ssma_scadc@1=runs/eval/ssma_scadc_s1)")
    return name, match["model"], match["seed"], Path(folder)


def load_evaluation(text: str) -> Evaluation:
    """Read the ``metrics.json`` of a ``NAME=DIR`` argument.

    Raises:
        DepthsegError: the folder has no metrics.json, or it is not an ``evaluate-seg`` result.
    """
    name, model, seed, folder = parse_eval_argument(text)
    path = folder / MARKER
    if not path.is_file():
        raise DepthsegError(f"{path}: not found (is {folder} a `depthseg evaluate-seg` output folder?)")
    try:
        metrics = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise DepthsegError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(metrics, dict) or metrics.get("kind") != KIND:
        raise DepthsegError(f"{path}: not an evaluate-seg result (kind is not {KIND!r})")
    missing = [k for k in REQUIRED_KEYS if k not in metrics]
    if missing:
        raise DepthsegError(f"{path}: missing keys {', '.join(missing)}")
    return Evaluation(name, model, seed, folder, metrics)


def class_lists(metrics: SegEvaluation) -> dict[str, list[int] | None]:
    """The fixed class lists of one metrics.json, ``{"all", "upper", "lower": [train ids] | None}`` (None: no
    regions): its ``classes`` or, in evaluations written before they were recorded, the classes with ground-truth
    pixels in its confusion matrices."""
    def of(scores: dict | None) -> list[int] | None:
        if scores is None:
            return None
        return [int(c) for c in scores["classes"]] if "classes" in scores else gt_classes(scores["confusion"])
    regions = metrics.get("regions") or {}
    return {"all": of(metrics), **{r: of(regions.get(r)) for r in REGION_NAMES}}


def group_evaluations(evaluations: Sequence[Evaluation]) -> list[ModelGroup]:
    """Group by model name, in order of first appearance.

    Raises:
        DepthsegError: a name given twice, or evaluations of different classes, frames or ground-truth class lists
            (their scores could not be compared).
    """
    names = [e.name for e in evaluations]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise DepthsegError(f"--eval names given twice: {', '.join(dup)} (tag seeds as NAME@SEED)")
    ref = evaluations[0]
    for e in evaluations[1:]:
        if e.metrics["class_names"] != ref.metrics["class_names"]:
            raise DepthsegError(f"{e.folder / MARKER}: other classes than {ref.folder / MARKER}")
        if sorted(e.metrics["frames"]) != sorted(ref.metrics["frames"]):
            raise DepthsegError(f"{e.folder / MARKER}: scored other frames than {ref.folder / MARKER} "
                                f"({len(e.metrics['frames'])} vs {len(ref.metrics['frames'])}); compare "
                                f"evaluations of one split")
        if class_lists(e.metrics) != class_lists(ref.metrics):
            raise DepthsegError(f"{e.folder / MARKER}: other ground-truth classes than {ref.folder / MARKER} (the "
                                f"same frames with other labels?); compare evaluations of one dataset")
    groups: dict[str, list[Evaluation]] = {}
    for e in evaluations:
        groups.setdefault(e.model, []).append(e)
    return [ModelGroup(model, tuple(runs)) for model, runs in groups.items()]


def stats(values: Sequence[float | None]) -> dict:
    """``{"mean", "std", "n", "values"}`` over the defined values (std: n - 1, None for fewer than two)."""
    defined = [float(v) for v in values if v is not None]
    n = len(defined)
    mean = sum(defined) / n if n else None
    std = math.sqrt(sum((v - mean) ** 2 for v in defined) / (n - 1)) if n > 1 else None
    return {"mean": mean, "std": std, "n": n, "values": list(values)}
