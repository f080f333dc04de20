"""The demo's ``summary.json`` and ``report.md``: every figure read from the run's own outputs.

``summary.json``::

    {"kind": "depthseg demo", "preset", "seed", "seeds", "split": "test", "tuning_split": "val",
     "classes": [train ids], "classes_upper": [...], "classes_lower": [...], "class_names": {id: name},
     "world": {...}, "budget": {training: steps},
     "models": {<model>: {"miou", "miou_upper", "miou_lower" (fixed class lists), "miou_benchmark",
                "miou_upper_benchmark", "miou_lower_benchmark" (a predicted class absent from the gt scores 0),
                "pixel_accuracy", "excluded" (classes outside the fixed list), "stray" (of those, the ones the
                model predicted), "iou": {class: IoU}, "eval_dir" (holding pred/<id>.png), "steps" (optimiser
                steps behind the model, its experts included), "trainings": {run: steps}, "depth", "n_runs",
                "std": {...}}},
     "comparisons": [{"a", "b", "metric", "diff", "lo", "hi", ...}],   (a minus b, 95 % bootstrap over drives)
     "verdicts": [sentence per comparison],
     "depth": {<source>: {"lower", "upper", "all", "split", "targets"}},   (test drives; val in "depth_val")
     "drives": {"train", "val", "test"}, "trained_in_sample": [...], "seconds": {<stage>: s, "total": s},
     "notes": [...]}

Model scores are the comparison's (``report/report.json``): for a seed group the mean over seeds, with the
standard deviations beside them. Depth scores are SCADC's convention (0 < gt <= 50 m, metres) of
``evaluate-depth --gt dense`` on the test (and validation) drives.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_json, atomic_write_text

if TYPE_CHECKING:
    from depthseg.depth.evaluate import DepthEvaluation


class ModelSummary(TypedDict, total=False):
    """``summary.json``'s ``models.<name>`` (fractions 0..1; None where undefined)."""

    miou: float | None
    miou_upper: float | None
    miou_lower: float | None
    miou_benchmark: float | None
    miou_upper_benchmark: float | None
    miou_lower_benchmark: float | None
    pixel_accuracy: float | None
    std: dict[str, float | None]
    n_runs: int
    excluded: list[str] | None
    stray: list[str] | None
    iou: dict[str, float | None]
    eval_dir: str | list[str]
    depth: str | None
    trainings: dict[str, int]
    steps: int | None


class Summary(TypedDict, total=False):
    """``summary.json`` (see the module doc; its keys are the demo's contract with its readers: the README's
    tables, ``tools/readme_results.py``, the tests)."""

    kind: str
    preset: str
    seed: int
    seeds: list[int]
    split: str
    tuning_split: str
    classes: list[int]
    classes_upper: list[int]
    classes_lower: list[int]
    class_names: dict[str, str]
    world: dict[str, Any]
    budget: dict[str, int]
    models: dict[str, ModelSummary]
    baseline: str
    comparisons: list[dict[str, Any]]
    verdicts: list[str]
    headline: str | None
    curves: dict[str, Any]
    curve_verdicts: list[str]
    depth: dict[str, dict[str, Any]]
    depth_val: dict[str, dict[str, Any]]
    depth_frames: dict[str, Any]
    drives: dict[str, list[str]]
    seconds: dict[str, float]
    notes: list[str]


SUMMARY_SCORES = {  # summary key -> report.json score key
    "miou": "miou_fixed",
    "miou_upper": "upper_miou_fixed",
    "miou_lower": "lower_miou_fixed",
    "miou_benchmark": "miou",
    "miou_upper_benchmark": "upper_miou",
    "miou_lower_benchmark": "lower_miou",
    "pixel_accuracy": "pixel_accuracy",
}
DEPTH_KEYS = ("rmse_m", "mae_m", "abs_rel", "delta1", "completeness", "completeness_delta1")
#: the thin upper-scene classes the paper's claim is about: their IoU is reported for every model
THIN_CLASSES = ("pole", "traffic light", "traffic sign", "person", "rider")
METRIC_TITLES = {"miou": "mIoU", "miou_upper": "upper mIoU", "miou_lower": "lower mIoU"}


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DepthsegError(f"{path}: not found (did the stage that writes it finish?)") from None
    except json.JSONDecodeError as e:
        raise DepthsegError(f"{path}: not valid JSON ({e})") from None


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_clean(x) for x in v]
    return v


def _depth_scores(out: Path, split: str) -> tuple[dict, dict]:
    metrics: DepthEvaluation = _read_json(out / "rgbd" / "eval" / "depth" / f"{split}-dense" / "metrics.json")
    scores = {s: {region: {k: v[k] for k in DEPTH_KEYS if k in v} for region, v in d["mean"]["scadc"].items()}
              for s, d in metrics["sources"].items()}
    return scores, metrics["frame_sets"]["scadc"]


def build_summary(out: Path, *, preset: str, seed: int, seeds: tuple[int, ...], world: dict, budget: dict,
                  trainings: dict[str, dict[str, int]], seconds: dict[str, float], scadc_targets: str,
                  split: str = "test", tuning_split: str = "val", notes: list[str] | None = None,
                  curves: dict | None = None) -> Summary:
    """``summary.json``'s content from the run's report, evaluations and depth evaluations under ``out``.

    Args:
        trainings: model (seed-free name) -> {training run: optimiser steps} of the trainings behind it.
        scadc_targets: what SCADC trained on (its config's ``data.target``).
        curves: :func:`build_curves`' result, when the preset has learning curves.
    """
    from depthseg.report.bootstrap import verdict

    report = _read_json(out / "report" / "report.json")
    names = dict(zip(report["class_names"], range(len(report["class_names"]))))
    models = {}
    for name, m in report["models"].items():
        entry = {key: m["scores"][src]["mean"] for key, src in SUMMARY_SCORES.items()}
        entry["std"] = {key: m["scores"][src]["std"] for key, src in SUMMARY_SCORES.items()}
        entry["n_runs"] = len(m["runs"])
        entry["excluded"] = m.get("excluded")
        entry["stray"] = m.get("stray")
        entry["iou"] = {c: m["iou"]["all"][c]["mean"] for c in report["class_names"]}
        entry["eval_dir"] = str(Path(m["folders"][0]).relative_to(out)) if len(m["folders"]) == 1 else \
            [str(Path(f).relative_to(out)) for f in m["folders"]]
        entry["depth"] = m.get("depth")
        runs = trainings.get(name, {})
        entry["trainings"] = runs
        entry["steps"] = sum(runs.values()) if runs else None
        models[name] = entry
    depth, frames = _depth_scores(out, split)
    depth_val, _ = _depth_scores(out, tuning_split)
    for source in depth:
        depth[source]["split"] = split
        depth[source]["targets"] = scadc_targets if source == "scadc" else None
    rgbd = out / "rgbd"
    drives = {s: _read_drives(rgbd, s) for s in ("train", tuning_split, split)}
    comparisons = report.get("comparisons") or []
    return _clean({
        "kind": "depthseg demo", "preset": preset, "seed": seed, "seeds": list(seeds),
        "split": report.get("split") or split, "tuning_split": tuning_split,
        "classes": report["classes"], "classes_upper": report["classes_upper"],
        "classes_lower": report["classes_lower"],
        "class_names": {str(names[c]): c for c in report["class_names"]},
        "world": world, "budget": budget, "models": models, "baseline": report["baseline"],
        "comparisons": comparisons, "verdicts": [verdict(c) for c in comparisons],
        "headline": headline(comparisons, models, report["baseline"]),
        "curves": curves or {}, "curve_verdicts": curve_sentences(curves or {}),
        "depth": depth, "depth_val": depth_val, "depth_frames": frames, "drives": drives,
        "seconds": {**{k: round(v, 1) for k, v in seconds.items()}, "total": round(sum(seconds.values()), 1)},
        "notes": [*(notes or []), *report.get("warnings", [])],
    })


PLATEAU_POINTS = 0.01  # a doubling of the steps that gains less than 1 point of mIoU: plateaued


def build_curves(out: Path, points: dict[str, list[tuple[int, Path]]]) -> dict:
    """Learning curves: for each model, ``[{"steps", "miou", "miou_upper", "miou_lower", "eval_dir"}]`` by steps
    (fixed-list scores of each point's ``evaluate-seg`` folder), and ``plateau``: the mIoU gained by the last
    doubling of the steps and whether it is below :data:`PLATEAU_POINTS`.

    Args:
        points: model -> ``[(total optimiser steps, evaluation folder)]``.
    """
    curves = {}
    for model, rows in points.items():
        curve = []
        for steps, folder in sorted(rows):
            m = _read_json(folder / "metrics.json")
            regions = m.get("regions") or {}
            curve.append({"steps": steps, "miou": m["miou_fixed"],
                          "miou_upper": (regions.get("upper") or {}).get("miou_fixed"),
                          "miou_lower": (regions.get("lower") or {}).get("miou_fixed"),
                          "eval_dir": str(folder.relative_to(out))})
        plateau = None
        if len(curve) >= 2 and curve[-1]["steps"] >= 2 * curve[-2]["steps"] * 0.99:
            gain = curve[-1]["miou"] - curve[-2]["miou"]
            plateau = {"from_steps": curve[-2]["steps"], "to_steps": curve[-1]["steps"], "gain": gain,
                       "plateaued": gain < PLATEAU_POINTS}
        curves[model] = {"points": curve, "plateau": plateau}
    return curves


def curve_sentences(curves: dict) -> list[str]:
    """One generated sentence a curve: plateaued or still learning at the last doubling."""
    out = []
    for model, c in curves.items():
        p = c["plateau"]
        if p is None:
            continue
        state = "plateaued" if p["plateaued"] else "still learning: the comparison at the smaller budget is " \
                                                   "under-trained"
        out.append(f"`{model}`: {100 * p['gain']:+.2f} mIoU from {p['from_steps']} to {p['to_steps']} optimiser steps "
                   f"({state}; plateau: less than {100 * PLATEAU_POINTS:.0f} point a doubling).")
    return out


def curve_figure(curves: dict, path: Path) -> Path:
    """``path``: test mIoU (fixed list) against total optimiser steps, one line a model."""
    from depthseg.report.figures import plt, save_figure

    fig, ax = plt.subplots(figsize=(6, 4))
    for model, c in curves.items():
        xs = [p["steps"] for p in c["points"]]
        ax.plot(xs, [100 * p["miou"] for p in c["points"]], marker="o", label=model)
        ax.plot(xs, [100 * (p["miou_upper"] or 0) for p in c["points"]], marker=".", linestyle="--",
                label=f"{model} (upper scene)")
    ax.set_xscale("log", base=2)
    ax.set_xlabel("optimiser steps behind the model (experts included)")
    ax.set_ylabel("test mIoU, fixed class list (%)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


#: the models that carry no depth content: SSMA + SCADC must beat the strongest of them for depth to be a result
CONTROLS = ("adapnet_rgb", "adapnet_rgb_matched", "ssma_shuffled", "ssma_rgb2")


def headline(comparisons: list[dict], models: dict, baseline: str, model: str = "ssma_scadc") -> str | None:
    """The generated headline: ``model`` against the strongest control (the control of highest test mIoU) on
    mIoU, in the words its interval supports; None when no such comparison exists."""
    controls = [c for c in CONTROLS if c in models and models[c]["miou"] is not None]
    if model not in models or not controls:
        return None
    strongest = max(controls, key=lambda c: models[c]["miou"])
    pick = [c for c in comparisons if c["a"] == model and c["b"] == strongest and c["metric"] == "miou"]
    if not pick:
        return None
    c = pick[0]
    d, lo, hi = (100 * c[k] for k in ("diff", "lo", "hi"))
    if lo > 0:
        words = f"SCADC depth adds {d:+.2f} [{lo:+.2f}, {hi:+.2f}] mIoU over the strongest control, `{strongest}`"
    elif hi < 0:
        words = (f"SSMA + SCADC depth scores {-d:.2f} [{-hi:.2f}, {-lo:.2f}] mIoU below the strongest control, "
                 f"`{strongest}`")
    else:
        words = (f"SSMA + SCADC depth is not separable from the strongest control, `{strongest}`: "
                 f"{d:+.2f} [{lo:+.2f}, {hi:+.2f}] mIoU")
    return words + f" (test drives, 95 % bootstrap interval, {c.get('n_seeds', 1)} seed(s))."


def _read_drives(rgbd: Path, split: str) -> list[str]:
    """The raw drives of a split, from the dataset's calibration records."""
    from depthseg.data.layout import DatasetLayout

    layout = DatasetLayout(rgbd)
    return sorted({layout.read_calib(f).source.drive for f in layout.read_split(split)})


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.2f}"


def _pm(v: float | None, s: float | None, n: int) -> str:
    if v is None:
        return "-"
    return _pct(v) if n < 2 or s is None else f"{100 * v:.2f} ± {100 * s:.2f}"


def _signed(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:+.2f}"


def model_table(summary: Summary) -> list[str]:
    """The segmentation table (markdown lines), fixed-list mIoU first."""
    lines = ["| model | depth | steps | mIoU | upper mIoU | lower mIoU | mIoU (benchmark) | pixel acc. | stray |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, m in summary["models"].items():
        n, sd = m["n_runs"], m["std"]
        lines.append(f"| {name} | {m['depth'] or 'none'} | {m['steps'] or '-'} | {_pm(m['miou'], sd['miou'], n)} | "
                     f"{_pm(m['miou_upper'], sd['miou_upper'], n)} | {_pm(m['miou_lower'], sd['miou_lower'], n)} | "
                     f"{_pm(m['miou_benchmark'], sd['miou_benchmark'], n)} | "
                     f"{_pm(m['pixel_accuracy'], sd['pixel_accuracy'], n)} | "
                     f"{', '.join(m.get('stray') or []) or '-'} |")
    return lines


def comparison_table(summary: Summary) -> list[str]:
    """Paired differences with their intervals (markdown lines)."""
    lines = ["| a | b | metric | a - b | 95 % interval |", "|---|---|---|---|---|"]
    for c in summary["comparisons"]:
        lines.append(f"| {c['a']} | {c['b']} | {METRIC_TITLES.get(c['metric'], c['metric'])} | {_signed(c['diff'])} | "
                     f"[{_signed(c['lo'])}, {_signed(c['hi'])}] |")
    return lines


def thin_class_table(summary: Summary) -> list[str]:
    """IoU of the thin classes for every model (markdown lines)."""
    models = summary["models"]
    lines = ["| class | " + " | ".join(models) + " |", "|---|" + "---|" * len(models)]
    for c in THIN_CLASSES:
        lines.append(f"| {c} | " + " | ".join(_pct(m["iou"].get(c)) for m in models.values()) + " |")
    return lines


def curve_table(summary: Summary) -> list[str]:
    """The learning curves' points (markdown lines)."""
    lines = ["| model | steps | mIoU | upper mIoU | lower mIoU |", "|---|---|---|---|---|"]
    for model, c in summary["curves"].items():
        for p in c["points"]:
            lines.append(f"| {model} | {p['steps']} | {_pct(p['miou'])} | {_pct(p['miou_upper'])} | "
                         f"{_pct(p['miou_lower'])} |")
    return lines


def depth_table(summary: Summary) -> list[str]:
    """SCADC against its inputs (markdown lines)."""
    lines = ["| source | trained on | lower RMSE (m) | upper RMSE (m) | lower δ<1.25 | upper δ<1.25 | "
             "upper completeness δ<1.25 |", "|---|---|---|---|---|---|---|"]

    def f(v):
        return "-" if v is None else f"{v:.3f}"

    for s, d in summary["depth"].items():
        lo, up = d.get("lower", {}), d.get("upper", {})
        lines.append(f"| {s} | {d.get('targets') or '-'} | {f(lo.get('rmse_m'))} | {f(up.get('rmse_m'))} | "
                     f"{f(lo.get('delta1'))} | {f(up.get('delta1'))} | {f(up.get('completeness_delta1'))} |")
    return lines


def render_report(summary: Summary) -> str:
    """``report.md``: the demo's figures and verdicts, read from ``summary`` (itself read from the run)."""
    w, split = summary["world"], summary["split"]
    names = summary["class_names"]

    def listed(ids):
        return ", ".join(names.get(str(i), str(i)) for i in ids)

    lines = [
        "# depthseg demo: does scene-complete depth help segmentation?", "",
        f"Preset `{summary['preset']}`, seed(s) {', '.join(map(str, summary['seeds']))}; synthetic world of "
        f"{w['drives']} drives x {w['frames_per_drive']} frames at {w['size']} ({w['train_frames']} training, "
        f"{w['val_frames']} validation and {w['test_frames']} test frames, split by drive). Every choice "
        f"(presets, learning rates, steps) was made on `{summary['tuning_split']}`; every score below is on "
        f"`{split}`, whose drives no network trained on.",
        "Training budget (optimiser steps): " + ", ".join(f"{k} {v}" for k, v in summary["budget"].items()) + ".",
        "", "## Verdicts", "",
        *([f"**{summary['headline']}**", ""] if summary.get("headline") else []),
        *[f"- {v}" for v in summary["verdicts"]],
        *[f"- {v}" for v in summary.get("curve_verdicts", [])],
        "", f"Intervals: 95 % paired bootstrap over the {len(summary['drives'][split])} `{split}` drives "
            "(drives resampled, confusion matrices re-accumulated"
            + (", seeds resampled in pairs" if len(summary["seeds"]) > 1 else "") + "). "
            "An interval holding 0 means the two models are not separable on this world.",
        "", f"## Segmentation (`{split}` drives)", "",
        *model_table(summary), "",
        f"mIoU, upper and lower mIoU are means over a fixed class list, the same for every model: the classes with "
        f"ground-truth pixels in the scored frames ({len(summary['classes'])}: {listed(summary['classes'])}; upper "
        f"scene {len(summary['classes_upper'])}, lower {len(summary['classes_lower'])}). Benchmark: the Cityscapes "
        f"convention, where a class predicted but absent from the ground truth scores 0 (stray: such classes). "
        f"Upper scene: above each column's top lidar return. Steps: optimiser steps behind the model, its experts "
        f"included.", "",
        "## Paired differences", "", *comparison_table(summary), "",
        "## Thin classes (IoU, whole image)", "", *thin_class_table(summary), "",
        *(["## Learning curves", "", *curve_table(summary), "", "![learning curves](learning_curve.png)", ""]
          if summary.get("curves") else []),
        f"## Depth (`{split}` drives, full-frame ground truth, SCADC's metric: 0 < gt <= 50 m)", "",
        *depth_table(summary), "",
        f"SCADC trained on `{summary['depth'].get('scadc', {}).get('targets')}` targets"
        + (" (KITTI's accumulated lidar ground truth: lower scene only; the dense ground truth only scores)"
           if summary["depth"].get("scadc", {}).get("targets") == "groundtruth" else
           " (an oracle: full-frame ground truth KITTI does not have)") + ".",
    ]
    dr = summary["drives"]
    lines += ["", "## What each network saw", "",
              f"- Scored (`{split}`) drives: {', '.join(dr[split])}.",
              f"- Choices made on the `{summary['tuning_split']}` drives: {', '.join(dr[summary['tuning_split']])}.",
              f"- SCADC and every segmenter trained on the training drives only: {', '.join(dr['train'])}.",
              *[f"- Note: {n}" for n in summary.get("notes", [])],
              "", "## Figures", "",
              "![mIoU by region](report/miou_regions.png)", "", "![per-class IoU](report/per_class_iou.png)", "",
              "![examples](report/examples.png)", "",
              "The full comparison (per-class tables, where depth helps most, confusion matrices) is "
              "[report/report.md](report/report.md).", "",
              "## Seconds per stage", "",
              "| stage | s |", "|---|---|",
              *[f"| {k} | {v:.1f} |" for k, v in summary["seconds"].items()], ""]
    return "\n".join(lines)


def write_summary(out: Path, summary: Summary) -> None:
    atomic_write_json(out / "summary.json", summary)
    atomic_write_text(out / "report.md", render_report(summary))


README_START = "<!-- demo-results:{name}:start -->"
README_END = "<!-- demo-results:{name}:end -->"


def results_block(summary: Summary, command: str) -> str:
    """The README's results section of one demo run: every table generated from its ``summary.json``."""
    split, seeds = summary["split"], ", ".join(map(str, summary["seeds"]))
    s = summary["seconds"]
    return "\n".join([
        f"Generated from `summary.json` of `{command}` by `tools/readme_results.py` (preset `{summary['preset']}`, "
        f"seed(s) {seeds}; scores on the `{split}` drives ({len(summary['drives'][split])} drives, "
        f"{summary['world']['test_frames']} frames); choices made on `{summary['tuning_split']}`; mIoU over the "
        f"fixed class list of {len(summary['classes'])} classes; {s['total']:.0f} s for all stages).", "",
        *model_table(summary), "", "Paired differences (95 % bootstrap over the test drives):", "",
        *comparison_table(summary), "",
        *([f"**{summary['headline']}**", ""] if summary.get("headline") else []),
        *[f"- {v}" for v in summary["verdicts"]], "",
        *(["Learning curves:", "", *curve_table(summary), "", *[f"- {v}" for v in summary["curve_verdicts"]], ""]
          if summary.get("curves") else []),
        "Thin classes (IoU):", "", *thin_class_table(summary), "",
        f"Depth on the `{split}` drives (SCADC's metric):", "", *depth_table(summary),
    ])


def replace_block(text: str, name: str, block: str, source: str = "README.md") -> str:
    """``text`` with the part between the ``demo-results:<name>`` markers replaced by ``block``.

    Raises:
        DepthsegError: the markers are missing, or not in order.
    """
    start, end = README_START.format(name=name), README_END.format(name=name)
    i, j = text.find(start), text.find(end)
    if i < 0 or j < i:
        raise DepthsegError(f"{source}: no `{start}` ... `{end}` section to fill")
    return text[:i + len(start)] + "\n" + block + "\n" + text[j:]
