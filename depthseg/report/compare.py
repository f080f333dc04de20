"""The comparison report (``depthseg compare``): every number read from ``evaluate-seg`` folders.

:func:`build_report` turns model groups (:mod:`depthseg.report.evaluations`) into ``report.json``'s content (fractions
0..1, differences to the baseline in fractions too); :func:`render_markdown` prints it as ``report.md`` (percent).
Nothing here types a number: a table cell is a value of the report dict, formatted.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from depthseg.errors import DepthsegError
from depthseg.report.evaluations import ModelGroup, stats

KIND = "depthseg compare"
VERSION = 1
# summary scores: key -> (region or None, key inside it, column title)
SCORES = {
    "miou": (None, "miou", "mIoU"),
    "pixel_accuracy": (None, "pixel_accuracy", "pixel acc."),
    "upper_miou": ("upper", "miou", "upper mIoU"),
    "lower_miou": ("lower", "miou", "lower mIoU"),
    "upper_miou_populated": ("upper", "miou_populated", "upper mIoU (populated)"),
    "lower_miou_populated": ("lower", "miou_populated", "lower mIoU (populated)"),
}
IOU_REGIONS = ("all", "upper", "lower")
TOP_GAINS, TOP_LOSSES = 5, 3


def score_of(metrics: dict, key: str) -> float | None:
    """A summary score (a key of :data:`SCORES`) of one metrics.json."""
    region, inner, _ = SCORES[key]
    scores = metrics if region is None else (metrics.get("regions") or {}).get(region)
    return None if scores is None else scores.get(inner)


def class_iou_of(metrics: dict, region: str, name: str) -> float | None:
    scores = metrics if region == "all" else (metrics.get("regions") or {}).get(region)
    return None if scores is None else scores["iou"].get(name)


def _diff(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a - b


def build_report(groups: Sequence[ModelGroup], baseline: str | None = None) -> dict:
    """``report.json``'s content.

    Args:
        groups: the models, in table order; each a run per seed.
        baseline: the model the differences are taken to (default: the first, the RGB-only row).

    Returns:
        ``{"kind", "version", "baseline", "class_names", "frames", "evaluations": [...], "models": {model:
        {"runs", "depth", "encoding", "scores": {key: stats}, "diff": {key: float | None}, "iou": {region:
        {class: stats}}, "iou_diff": {region: {class: float | None}}, "confusion": [[int]]}},
        "depth_helps_most": {model: [{"class", "baseline", "model", "diff", "diff_upper", "diff_lower"}]}}``;
        ``stats`` is ``{"mean", "std", "n", "values"}``; differences are of means.
    """
    if not groups:
        raise DepthsegError("compare needs at least one --eval")
    by_name = {g.model: g for g in groups}
    baseline = baseline or groups[0].model
    if baseline not in by_name:
        raise DepthsegError(f"--baseline {baseline!r} is none of the models: {', '.join(by_name)}")
    class_names = list(groups[0].first.metrics["class_names"])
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
        "warnings": notes,
        "kind": KIND,
        "version": VERSION,
        "baseline": baseline,
        "class_names": class_names,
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
    header = ["model", "depth", "runs"]
    for key in ("miou", "pixel_accuracy", "upper_miou", "lower_miou"):
        header += [SCORES[key][2], "Δ"]
    header += [SCORES["upper_miou_populated"][2], SCORES["lower_miou_populated"][2]]
    rows = []
    for name, m in models.items():
        depth = m["depth"] or "none (RGB)"
        row = [f"`{name}`", depth if isinstance(depth, str) else "mixed: " + ", ".join(depth), str(len(m["runs"]))]
        for key in ("miou", "pixel_accuracy", "upper_miou", "lower_miou"):
            row += [pct_stats(m["scores"][key]), "" if name == base else signed(m["diff"][key])]
        row += [pct_stats(m["scores"]["upper_miou_populated"]), pct_stats(m["scores"]["lower_miou_populated"])]
        rows.append(row)
    lines += _table(header, rows)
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


def format_summary(report: dict) -> str:
    """The summary table as plain text (printed at the end of ``depthseg compare`` and the demo)."""
    base = report["baseline"]
    keys = ("miou", "pixel_accuracy", "upper_miou", "lower_miou")
    width = max(len(n) for n in [*report["models"], "model"])
    head = f"{'model':<{width}}  " + "  ".join(f"{SCORES[k][2]:>16}" for k in keys)
    lines = [head, "-" * len(head)]
    for name, m in report["models"].items():
        cells = []
        for k in keys:
            cell = pct_stats(m["scores"][k])
            if name != base:
                cell += f" ({signed(m['diff'][k])})"
            cells.append(f"{cell:>16}")
        lines.append(f"{name:<{width}}  " + "  ".join(cells))
    lines.append(f"percent; in brackets: difference to {base}")
    return "\n".join(lines)
