"""Write a comparison report folder: ``report.md``, ``report.json`` and the PNGs beside them, atomically."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_json, atomic_write_text
from depthseg.io.staging import StagedDir
from depthseg.report.compare import build_report, render_markdown
from depthseg.report.evaluations import group_evaluations, load_evaluation
from depthseg.report.qualitative import grid_columns, pick_frames

MARKER = "report.json"


def write_report(eval_args: Sequence[str], out: str | Path, *, baseline: str | None = None, examples: int = 4,
                 overwrite: bool = False, pairs: Sequence[tuple[str, str]] | None = None, bootstrap: int = 1000,
                 bootstrap_seed: int = 0) -> dict:
    """Read the evaluations, build the report and publish ``out``.

    Args:
        eval_args: ``NAME=DIR`` (``NAME`` may carry ``@SEED``; one group a model).
        out: the report folder; an existing report is replaced only with ``overwrite``.
        baseline: the model the differences are taken to (default: the first).
        examples: frames in the qualitative grid (0 = none).
        pairs: ``(a, b)`` models whose paired bootstrap difference ``a - b`` is reported (default: every model
            against the baseline).
        bootstrap, bootstrap_seed: resamples (0 = no paired differences) and seed of the bootstrap over drives.

    Returns:
        the report dict written as ``report.json``.
    """
    groups = group_evaluations([load_evaluation(a) for a in eval_args])
    report = build_report(groups, baseline, pairs=pairs, n_resamples=bootstrap, bootstrap_seed=bootstrap_seed)
    from depthseg.report import figures as fig  # matplotlib only when a report is drawn

    stage = StagedDir(out, overwrite, marker=MARKER, tool="compare")
    try:
        root = stage.path
        files: dict[str, str] = {}
        notes: list[str] = []
        files["miou_regions"] = fig.miou_regions_figure(report, root / "miou_regions.png").name
        files["per_class_iou"] = fig.per_class_figure(report, root / "per_class_iou.png").name
        for name in report["depth_helps_most"]:
            files[f"delta_{name}"] = fig.delta_figure(report, name, root / f"delta_{name}.png").name
        for name, m in report["models"].items():
            files[f"confusion_{name}"] = fig.confusion_figure(
                m["confusion"], report["class_names"], name, root / f"confusion_{name}.png").name
        frame_ids = pick_frames(groups[0].first.metrics["frames"], examples)
        if frame_ids:
            try:
                columns, grid_notes = grid_columns(groups, frame_ids)
                notes += grid_notes
                files["qualitative"] = fig.qualitative_figure(columns, root / "examples.png").name
            except DepthsegError as e:
                notes.append(f"examples left out: {e}")
        report["figures"] = files
        report["notes"] = notes
        atomic_write_json(root / MARKER, report)
        atomic_write_text(root / "report.md", render_markdown(report, files, notes))
        stage.publish()
    except BaseException:
        stage.discard()
        raise
    return report
