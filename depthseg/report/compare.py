"""The comparison report (``depthseg compare``): every number read from ``evaluate-seg`` folders.

:func:`build_report` turns model groups (:mod:`depthseg.report.evaluations`) into ``report.json``'s content (fractions
0..1, differences to the baseline in fractions too); :func:`render_markdown` prints it as ``report.md`` (percent).
Nothing here types a number: a table cell is a value of the report dict, formatted, and a verdict on a difference
is the sentence its bootstrap interval supports (:func:`depthseg.report.bootstrap.verdict`).

Two mIoUs: ``miou`` (the benchmark convention: the mean over the classes in the ground truth or the prediction, a
class predicted but absent from the ground truth scoring 0) and ``miou_fixed`` (the mean over the fixed class list,
the classes with ground-truth pixels in the scored frames: the same for every model, see
:func:`depthseg.segmentation.metrics.fixed_list_scores`). The paired differences are of the fixed-list ones.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from depthseg.errors import DepthsegError
from depthseg.report.bootstrap import METRICS, pair_runs, paired_difference, verdict
from depthseg.report.evaluations import ModelGroup, class_lists, stats
from depthseg.segmentation.evaluate import SegEvaluation
from depthseg.segmentation.metrics import fixed_list_scores, gt_classes

KIND = "depthseg compare"
VERSION = 1
# summary scores: key -> (region or None, key inside it, column title)
SCORES = {
    "miou": (None, "miou", "mIoU"),
    "miou_fixed": (None, "miou_fixed", "mIoU (fixed list)"),
    "pixel_accuracy": (None, "pixel_accuracy", "pixel acc."),
    "upper_miou": ("upper", "miou", "upper mIoU"),
    "upper_miou_fixed": ("upper", "miou_fixed", "upper mIoU (fixed list)"),
    "lower_miou": ("lower", "miou", "lower mIoU"),
    "lower_miou_fixed": ("lower", "miou_fixed", "lower mIoU (fixed list)"),
    "upper_miou_populated": ("upper", "miou_populated", "upper mIoU (populated)"),
    "lower_miou_populated": ("lower", "miou_populated", "lower mIoU (populated)"),
}
# a bootstrap metric (depthseg.report.bootstrap.METRICS) -> its column title: the fixed-list scores
SCORES_OF_METRIC = {"miou": SCORES["miou_fixed"][2], "miou_upper": SCORES["upper_miou_fixed"][2],
                    "miou_lower": SCORES["lower_miou_fixed"][2]}
IOU_REGIONS = ("all", "upper", "lower")
TOP_GAINS, TOP_LOSSES = 5, 3


def score_of(metrics: SegEvaluation, key: str) -> float | None:
    """A summary score (a key of :data:`SCORES`) of one metrics.json."""
    region, inner, _ = SCORES[key]
    scores = metrics if region is None else (metrics.get("regions") or {}).get(region)
    if scores is None:
        return None
    if inner == "miou_fixed" and inner not in scores:  # an evaluation written before the fixed list
        return fixed_list_scores(scores["confusion"], gt_classes(scores["confusion"]),
                                 metrics["class_names"])["miou_fixed"]
    return scores.get(inner)


def class_iou_of(metrics: SegEvaluation, region: str, name: str) -> float | None:
    scores = metrics if region == "all" else (metrics.get("regions") or {}).get(region)
    return None if scores is None else scores["iou"].get(name)


def _diff(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a - b


def parse_pair(text: str) -> tuple[str, str]:
    """``A:B`` (``--pair``) -> ``(A, B)``: the difference ``A - B``."""
    a, sep, b = text.partition(":")
    if not sep or not a or not b or a == b:
        raise DepthsegError(f"--pair {text!r}: expected A:B with two model names (the difference A - B)")
    return a, b


def _stray(metrics: SegEvaluation, classes: Sequence[int], class_names: Sequence[str]) -> list[str]:
    return fixed_list_scores(metrics["confusion"], classes, class_names)["stray"]


def comparisons(groups: Sequence[ModelGroup], pairs: Sequence[tuple[str, str]], lists: dict[str, list[int] | None],
                n_resamples: int = 1000, seed: int = 0, implicit: bool = False) -> tuple[list[dict], list[str]]:
    """The paired bootstrap differences (:func:`depthseg.report.bootstrap.paired_difference`) of each pair for each
    fixed-list mIoU (whole image, upper, lower scene), and notes on what was left out.

    Args:
        groups: the models.
        pairs: ``(a, b)`` model names, the difference ``a - b``.
        lists: the fixed class lists, ``{"all", "upper", "lower": [train ids] | None}``.
        n_resamples, seed: of the bootstrap (0 resamples: no comparison).
        implicit: the pairs are the default ones: a pair whose seed runs cannot be paired
            (:func:`depthseg.report.bootstrap.pair_runs`) is left out with a note instead of being an error.
    """
    by_name = {g.model: g for g in groups}
    for a, b in pairs:
        for name in (a, b):
            if name not in by_name:
                raise DepthsegError(f"--pair {a}:{b}: {name!r} is none of the models: {', '.join(by_name)}")
    if not pairs or n_resamples == 0:
        return [], []
    old = [e.name for g in groups for e in g.runs if not e.metrics.get("per_drive")]
    if old:
        return [], [f"paired differences left out: {', '.join(f'`{n}`' for n in old)} record no per-drive confusion "
                    f"matrices (evaluated before evaluate-seg wrote `per_drive`; evaluate again)"]
    out, notes = [], []
    for metric, region in METRICS.items():
        if lists[region] is None:  # no lidar, no regions: the report has no region scores at all
            continue
        for a, b in pairs:
            runs = [{e.seed: e.metrics["per_drive"] for e in by_name[n].runs} for n in (a, b)]
            try:
                pair_runs(runs[0], runs[1], (a, b))
            except DepthsegError as e:
                if not implicit:
                    raise
                if metric == "miou":
                    notes.append(f"paired differences left out: {e}")
                continue
            out.append(paired_difference(runs[0], runs[1], metric, lists[region], n_resamples=n_resamples,
                                         seed=seed, names=(a, b)))
    return out, notes


def build_report(groups: Sequence[ModelGroup], baseline: str | None = None,
                 pairs: Sequence[tuple[str, str]] | None = None, n_resamples: int = 1000,
                 bootstrap_seed: int = 0) -> dict:
    """``report.json``'s content.

    Args:
        groups: the models, in table order; each a run per seed.
        baseline: the model the differences are taken to (default: the first, the RGB-only row).
        pairs: the paired bootstrap comparisons ``(a, b)``, the difference ``a - b`` (default: every model against
            the baseline; those whose seed runs cannot be paired are then left out with a note).
        n_resamples, bootstrap_seed: of the bootstrap over drives (0 resamples: no comparison).

    Returns:
        ``{"kind", "version", "baseline", "class_names", "classes", "classes_upper", "classes_lower",
        "class_list_names", "frames", "evaluations": [...], "models": {model: {"runs", "depth", "encoding",
        "scores": {key: stats}, "diff": {key: float | None}, "iou": {region: {class: stats}}, "iou_diff": {region:
        {class: float | None}}, "confusion": [[int]], "excluded": [names], "stray": [names]}}, "depth_helps_most":
        {model: [{"class", "baseline", "model", "diff", "diff_upper", "diff_lower"}]}, "comparisons": [...]}``;
        ``stats`` is ``{"mean", "std", "n", "values"}``; differences are of means; ``classes*`` are the fixed class
        lists (train ids; ``None`` without regions), ``excluded`` the classes outside the whole image's list and
        ``stray`` those of them the model predicted (in any run); ``comparisons`` holds
        :func:`depthseg.report.bootstrap.paired_difference` results.
    """
    if not groups:
        raise DepthsegError("compare needs at least one --eval")
    by_name = {g.model: g for g in groups}
    baseline = baseline or groups[0].model
    if baseline not in by_name:
        raise DepthsegError(f"--baseline {baseline!r} is none of the models: {', '.join(by_name)}")
    class_names = list(groups[0].first.metrics["class_names"])
    lists = class_lists(groups[0].first.metrics)  # group_evaluations checked that every evaluation shares them
    implicit = pairs is None
    if implicit:
        pairs = [(g.model, baseline) for g in groups if g.model != baseline]
    compared, compare_notes = comparisons(groups, pairs, lists, n_resamples, bootstrap_seed, implicit)
    excluded = [c for i, c in enumerate(class_names) if i not in set(lists["all"])]
    models: dict[str, dict] = {}
    for g in groups:
        runs = [e.metrics for e in g.runs]
        depth = sorted({m.get("depth") or "none" for m in runs})  # the runs of a group should share one
        entry = {
            "runs": [e.name for e in g.runs],
            "folders": [str(e.folder) for e in g.runs],
            "depth": runs[0].get("depth") if len(depth) == 1 else depth,
            "encoding": runs[0].get("encoding"),
            "scores": {key: stats([score_of(m, key) for m in runs]) for key in SCORES},
            "iou": {region: {c: stats([class_iou_of(m, region, c) for m in runs]) for c in class_names}
                    for region in IOU_REGIONS},
            # summed over the runs: the confusion figure of a seed group shows all of its runs
            "confusion": np.sum([np.asarray(m["confusion"], np.int64) for m in runs], axis=0).tolist(),
            "excluded": excluded,
            "stray": [c for c in class_names if any(c in _stray(m, lists["all"], class_names) for m in runs)],
        }
        models[g.model] = entry
    base = models[baseline]
    for entry in models.values():
        entry["diff"] = {k: _diff(entry["scores"][k]["mean"], base["scores"][k]["mean"]) for k in SCORES}
        entry["iou_diff"] = {r: {c: _diff(entry["iou"][r][c]["mean"], base["iou"][r][c]["mean"])
                                 for c in class_names} for r in IOU_REGIONS}
    helps = {}
    for model, entry in models.items():
        if model == baseline:
            continue
        rows = [{"class": c, "baseline": base["iou"]["all"][c]["mean"], "model": entry["iou"]["all"][c]["mean"],
                 "diff": entry["iou_diff"]["all"][c], "diff_upper": entry["iou_diff"]["upper"][c],
                 "diff_lower": entry["iou_diff"]["lower"][c]}
                for c in class_names if entry["iou_diff"]["all"][c] is not None]
        helps[model] = sorted(rows, key=lambda r: -r["diff"])
    first = groups[0].first
    notes = []
    scored = set(first.metrics.get("drives") or ())
    for g in groups:
        for e in g.runs:
            seen = scored & set((e.metrics.get("model") or {}).get("trained_drives") or ())
            if seen:
                notes.append(f"`{e.name}` trained on scored drives: {', '.join(sorted(seen))} (its scores are not "
                             f"held-out scores)")
    return {
        "warnings": notes + compare_notes,
        "kind": KIND,
        "version": VERSION,
        "baseline": baseline,
        "class_names": class_names,
        "classes": lists["all"],
        "classes_upper": lists["upper"],
        "classes_lower": lists["lower"],
        "class_list_names": [class_names[c] for c in lists["all"]],
        "frames": len(first.metrics["frames"]),
        "data": first.metrics.get("data"),
        "split": first.metrics.get("split"),
        "evaluations": [{"name": e.name, "model": e.model, "seed": e.seed, "folder": str(e.folder),
                         "checkpoint": e.metrics.get("checkpoint"), "depth": e.metrics.get("depth"),
                         "encoding": e.metrics.get("encoding"), "frames": len(e.metrics["frames"]),
                         "drives": e.metrics.get("drives"), "step": (e.metrics.get("model") or {}).get("step"),
                         "trained_drives": (e.metrics.get("model") or {}).get("trained_drives")}
                        for g in groups for e in g.runs],
        "models": models,
        "depth_helps_most": helps,
        "comparisons": compared,
    }


def pct(value: float | None) -> str:
    """A fraction as percent with one decimal; ``n/a`` for None."""
    return "n/a" if value is None else f"{100 * value:.1f}"


def pct_stats(s: dict) -> str:
    """Mean (+- std over seeds) in percent."""
    if s["std"] is None:
        return pct(s["mean"])
    return f"{pct(s['mean'])} ± {pct(s['std'])}"


def signed(value: float | None) -> str:
    """A difference in percentage points with its sign."""
    return "n/a" if value is None else f"{100 * value:+.1f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|",
            *("| " + " | ".join(r) + " |" for r in rows)]


def render_markdown(report: dict, figures: dict[str, str] | None = None, notes: Sequence[str] = ()) -> str:
    """``report.md``: the summary table, per-class IoU, where depth helps most, figures."""
    figures = figures or {}
    base = report["baseline"]
    models = report["models"]
    seeded = any(len(m["runs"]) > 1 for m in models.values())
    lines = ["# Segmentation comparison", ""]
    lines.append(f"{report['frames']} frames of split `{report['split']}` of `{report['data']}`; IoU in percent; "
                 f"Δ: difference to `{base}` in percentage points. Upper scene: above each column's top lidar "
                 f"return; lower: the rest. Populated: mean over the classes with at least 1 % of the region's "
                 f"labelled pixels.")
    if seeded:
        lines.append("Models run with several seeds show mean ± sample standard deviation over their runs; Δ is "
                     "the difference of means.")
    lines.append("")
    lines.append("## Summary")
    lines.append("")
    lines.append("mIoU: the benchmark convention, the mean over the classes in the ground truth or the prediction "
                 "(a class predicted but absent from the ground truth scores 0, so a stray prediction lowers it). "
                 "mIoU (fixed list): the mean over the classes with ground-truth pixels in the scored frames (in "
                 "the region, for a region), the same classes for every model.")
    lines.append("")
    keys = ("miou", "miou_fixed", "pixel_accuracy", "upper_miou", "upper_miou_fixed", "lower_miou",
            "lower_miou_fixed")
    header = ["model", "depth", "runs"]
    for key in keys:
        header += [SCORES[key][2], "Δ"]
    header += [SCORES["upper_miou_populated"][2], SCORES["lower_miou_populated"][2]]
    rows = []
    for name, m in models.items():
        depth = m["depth"] or "none (RGB)"
        row = [f"`{name}`", depth if isinstance(depth, str) else "mixed: " + ", ".join(depth), str(len(m["runs"]))]
        for key in keys:
            row += [pct_stats(m["scores"][key]), "" if name == base else signed(m["diff"][key])]
        row += [pct_stats(m["scores"]["upper_miou_populated"]), pct_stats(m["scores"]["lower_miou_populated"])]
        rows.append(row)
    lines += _table(header, rows)
    names = report["class_names"]
    listed = report.get("class_list_names") or []
    lines += ["", f"Fixed class list ({len(listed)} classes with ground-truth pixels in the scored frames): "
              + ", ".join(listed) + "."]
    for region in ("upper", "lower"):
        if report.get(f"classes_{region}") is not None:
            lines.append(f"{region.capitalize()} scene ({len(report[f'classes_{region}'])}): "
                         + ", ".join(names[c] for c in report[f"classes_{region}"]) + ".")
    excluded = next(iter(models.values())).get("excluded") or []
    if excluded:
        lines.append("Not in the list (no ground-truth pixels): " + ", ".join(excluded) + ".")
    for name, m in models.items():
        if m.get("stray"):
            lines.append(f"`{name}` predicts classes absent from the ground truth (stray): "
                         + ", ".join(m["stray"]) + ".")
    lines += _comparison_lines(report)
    if "miou_regions" in figures:
        lines += ["", f"![mIoU per region]({figures['miou_regions']})"]
    lines += ["", "## Per-class IoU (whole image)", ""]
    rows = []
    for c in report["class_names"]:
        row = [c]
        for name, m in models.items():
            row.append(pct_stats(m["iou"]["all"][c]))
            if name != base:
                row.append(signed(m["iou_diff"]["all"][c]))
        rows.append(row)
    header = ["class"]
    for name in models:
        header += [f"`{name}`"] + ([] if name == base else ["Δ"])
    lines += _table(header, rows)
    if "per_class_iou" in figures:
        lines += ["", f"![per-class IoU]({figures['per_class_iou']})"]
    if report["depth_helps_most"]:
        lines += ["", "## Where depth helps most", ""]
        lines.append(f"Classes by IoU gain over `{base}` (the {TOP_GAINS} largest gains and {TOP_LOSSES} largest "
                     f"losses), with the gain in the upper and lower scene.")
        for name, helps in report["depth_helps_most"].items():
            pick = helps[:TOP_GAINS] + [r for r in helps[-TOP_LOSSES:] if r not in helps[:TOP_GAINS]
                                        and r["diff"] < 0]
            lines += ["", f"### `{name}`", ""]
            lines += _table(["class", f"`{base}`", f"`{name}`", "Δ", "Δ upper", "Δ lower"],
                            [[r["class"], pct(r["baseline"]), pct(r["model"]), signed(r["diff"]),
                              signed(r["diff_upper"]), signed(r["diff_lower"])] for r in pick])
            if f"delta_{name}" in figures:
                lines += ["", f"![IoU gain of {name}]({figures[f'delta_{name}']})"]
    confusions = [(n, figures[f"confusion_{n}"]) for n in models if f"confusion_{n}" in figures]
    if confusions:
        lines += ["", "## Confusion matrices", "", "Rows: ground truth; columns: prediction; each row normalised "
                  "to 100 % (recall on the diagonal); seed groups summed over their runs.", ""]
        lines += [f"![confusion of {n}]({path})" for n, path in confusions]
    if "qualitative" in figures:
        lines += ["", "## Examples", "", "Image, ground truth, each model's prediction and the depth maps the "
                  "models used; the white line is the lidar's top-most return in each column (above it: the "
                  "upper scene).", "", f"![examples]({figures['qualitative']})"]
    lines += ["", "## Evaluations", ""]
    lines += _table(["name", "folder", "checkpoint", "training steps", "depth", "encoding", "frames"],
                    [[f"`{e['name']}`", f"`{e['folder']}`", f"`{e['checkpoint']}`" if e["checkpoint"] else "-",
                      "-" if e["step"] is None else str(e["step"]), e["depth"] or "-", e["encoding"] or "-",
                      str(e["frames"])] for e in report["evaluations"]])
    drives = report["evaluations"][0].get("drives")
    if drives:
        lines += ["", f"Scored drives ({len(drives)}): " + ", ".join(f"`{d}`" for d in drives) + "."]
    for e in report["evaluations"]:
        if e.get("trained_drives"):
            lines += ["", f"`{e['name']}` trained on {len(e['trained_drives'])} drives: "
                      + ", ".join(f"`{d}`" for d in e["trained_drives"]) + "."]
    notes = [*report.get("warnings", ()), *notes]
    if notes:
        lines += ["", "## Notes", "", *(f"- {n}" for n in notes)]
    return "\n".join(lines) + "\n"


def _comparison_lines(report: dict) -> list[str]:
    compared = report.get("comparisons") or []
    if not compared:
        return []
    levels = sorted({c["level"] for c in compared})
    lines = ["", "## Paired differences", "",
             "Differences of the fixed-list mIoU in percentage points, with a paired percentile-bootstrap "
             "interval: each resample draws the scored drives with replacement (the same drives for both models), "
             "and with several seeds also the seed pairs, and recomputes both mIoUs from the drives' confusion "
             f"matrices ({compared[0]['n_resamples']} resamples).", ""]
    title = f"{100 * levels[0]:g} % interval" if len(levels) == 1 else "interval"
    lines += _table(["a", "b", "metric", "diff", title],
                    [[f"`{c['a']}`", f"`{c['b']}`", SCORES_OF_METRIC[c["metric"]], signed2(c["diff"]),
                      f"[{signed2(c['lo'])}, {signed2(c['hi'])}]"] for c in compared])
    lines += ["", *(f"- {verdict(c)}" for c in compared)]
    return lines



def signed2(value: float | None) -> str:
    """A difference in percentage points with its sign and two decimals."""
    return "n/a" if value is None else f"{100 * value:+.2f}"


def format_summary(report: dict) -> str:
    """The summary table as plain text (printed at the end of ``depthseg compare`` and the demo)."""
    base = report["baseline"]
    keys = ("miou", "miou_fixed", "pixel_accuracy", "upper_miou", "lower_miou")
    width = max(len(n) for n in [*report["models"], "model"])
    head = f"{'model':<{width}}  " + "  ".join(f"{SCORES[k][2]:>17}" for k in keys)
    lines = [head, "-" * len(head)]
    for name, m in report["models"].items():
        cells = []
        for k in keys:
            cell = pct_stats(m["scores"][k])
            if name != base:
                cell += f" ({signed(m['diff'][k])})"
            cells.append(f"{cell:>17}")
        lines.append(f"{name:<{width}}  " + "  ".join(cells))
    lines.append(f"percent; in brackets: difference to {base}; mIoU: benchmark convention (stray predictions "
                 f"score 0), fixed list: the classes of the ground truth")
    if report.get("comparisons"):
        lines.append("paired differences of the fixed-list mIoU, bootstrap over drives:")
        lines += [f"  {verdict(c)}" for c in report["comparisons"]]
    return "\n".join(lines)
