"""The demo's ``summary.json`` and ``report.md``: every figure read from the run's own outputs.

``summary.json``::

    {"kind": "depthseg demo", "preset", "seed", "seeds", "world": {drives, frames_per_drive, size, ...},
     "budget": {stage: steps}, "models": {<model>: {miou, miou_upper, miou_lower, miou_upper_populated,
     miou_lower_populated, pixel_accuracy, eval_dir, n_runs, std: {...}}},
     "depth": {<source>: {"lower": {...}, "upper": {...}, "all": {...}}}, "drives": {"train", "val"},
     "seconds": {<stage>: s, "total": s}}

Model scores are the comparison's (``report/report.json``): for a seed group the mean over seeds, with the
standard deviations beside them. Depth scores are SCADC's convention (0 < gt <= 50 m, metres) of
``evaluate-depth --gt dense`` on the validation drives.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_json, atomic_write_text

SUMMARY_SCORES = {  # summary key -> report.json score key
    "miou": "miou",
    "pixel_accuracy": "pixel_accuracy",
    "miou_upper": "upper_miou",
    "miou_lower": "lower_miou",
    "miou_upper_populated": "upper_miou_populated",
    "miou_lower_populated": "lower_miou_populated",
}
DEPTH_KEYS = ("rmse_m", "mae_m", "abs_rel", "delta1", "completeness", "completeness_delta1")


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


def build_summary(out: Path, *, preset: str, seed: int, seeds: tuple[int, ...], world: dict, budget: dict,
                  seconds: dict[str, float]) -> dict:
    """``summary.json``'s content from the run's report, evaluations and depth evaluation under ``out``."""
    report = _read_json(out / "report" / "report.json")
    models = {}
    for name, m in report["models"].items():
        entry = {key: m["scores"][src]["mean"] for key, src in SUMMARY_SCORES.items()}
        entry["std"] = {key: m["scores"][src]["std"] for key, src in SUMMARY_SCORES.items()}
        entry["n_runs"] = len(m["runs"])
        entry["eval_dir"] = str(Path(m["folders"][0]).relative_to(out)) if len(m["folders"]) == 1 else \
            [str(Path(f).relative_to(out)) for f in m["folders"]]
        entry["depth"] = m.get("depth")
        models[name] = entry
    depth_metrics = _read_json(out / "rgbd" / "eval" / "depth" / "val-dense" / "metrics.json")
    depth = {s: {region: {k: v[k] for k in DEPTH_KEYS if k in v}
                 for region, v in d["mean"]["scadc"].items()}
             for s, d in depth_metrics["sources"].items()}
    rgbd = out / "rgbd"
    drives = {split: _read_drives(rgbd, split) for split in ("train", "val")}
    return _clean({
        "kind": "depthseg demo", "preset": preset, "seed": seed, "seeds": list(seeds), "world": world,
        "budget": budget, "models": models, "baseline": report["baseline"], "depth": depth,
        "depth_frames": depth_metrics["frame_sets"]["scadc"], "drives": drives,
        "seconds": {**{k: round(v, 1) for k, v in seconds.items()}, "total": round(sum(seconds.values()), 1)},
        "notes": report.get("notes", []),
    })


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


def render_report(summary: dict) -> str:
    """``report.md``: the demo's figures, read from ``summary`` (itself read from the run)."""
    w, base = summary["world"], summary["baseline"]
    lines = [
        "# depthseg demo: does scene-complete depth help segmentation?", "",
        f"Preset `{summary['preset']}`, seed(s) {', '.join(map(str, summary['seeds']))}; synthetic world of "
        f"{w['drives']} drives x {w['frames_per_drive']} frames at {w['size']} ({w['train_frames']} training and "
        f"{w['val_frames']} validation frames, split by drive).",
        "Training budget (optimiser steps): " + ", ".join(f"{k} {v}" for k, v in summary["budget"].items()) + ".",
        "", "## Segmentation (validation drives)", "",
        "| model | depth | mIoU | Δ | upper mIoU | Δ | lower mIoU | Δ | upper mIoU (populated) | pixel acc. |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    b = summary["models"][base]
    for name, m in summary["models"].items():
        n = m["n_runs"]

        def d(key, m=m, name=name):
            if m[key] is None or b[key] is None or name == base:
                return "-"
            return f"{100 * (m[key] - b[key]):+.2f}"

        lines.append(f"| {name} | {m['depth'] or 'none'} | {_pm(m['miou'], m['std']['miou'], n)} | {d('miou')} | "
                     f"{_pm(m['miou_upper'], m['std']['miou_upper'], n)} | {d('miou_upper')} | "
                     f"{_pm(m['miou_lower'], m['std']['miou_lower'], n)} | {d('miou_lower')} | "
                     f"{_pm(m['miou_upper_populated'], m['std']['miou_upper_populated'], n)} | "
                     f"{_pm(m['pixel_accuracy'], m['std']['pixel_accuracy'], n)} |")
    lines += ["", f"Δ: difference to `{base}` in points. Upper scene: above each column's top lidar return; "
              "populated: classes holding at least 1 % of the region's pixels.", ""]
    if len(summary["seeds"]) < 2:
        lines += ["One seed: differences of a point or two are within seed noise here; `depthseg demo --full` "
                  "trains three seeds and reports mean ± std.", ""]
    lines += ["## Depth (validation drives, full-frame ground truth, SCADC's metric: 0 < gt <= 50 m)", "",
              "| source | lower RMSE (m) | upper RMSE (m) | lower δ<1.25 | upper δ<1.25 | upper completeness δ<1.25 |",
              "|---|---|---|---|---|---|"]
    for s, d in summary["depth"].items():
        lo, up = d.get("lower", {}), d.get("upper", {})

        def f(v):
            return "-" if v is None else f"{v:.3f}"

        lines.append(f"| {s} | {f(lo.get('rmse_m'))} | {f(up.get('rmse_m'))} | {f(lo.get('delta1'))} | "
                     f"{f(up.get('delta1'))} | {f(up.get('completeness_delta1'))} |")
    dr = summary["drives"]
    lines += ["", "## What each network saw", "",
              f"- Scored (validation) drives: {', '.join(dr['val'])}.",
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


def write_summary(out: Path, summary: dict) -> None:
    atomic_write_json(out / "summary.json", summary)
    atomic_write_text(out / "report.md", render_report(summary))
