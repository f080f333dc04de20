"""PNG figures of the comparison report (matplotlib, Agg): bars, confusion matrices, the qualitative grid.

Each function takes the report dict (:func:`depthseg.report.compare.build_report`) or arrays it was given and
writes one PNG; nothing is computed here that a table does not show too.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from depthseg.io.atomic import atomic_write_bytes  # noqa: E402
from depthseg.io.labels import colorize_train_ids  # noqa: E402


def save_figure(fig, path: Path) -> Path:
    def write(f):
        fig.savefig(f, format="png", dpi=100, bbox_inches="tight")
    atomic_write_bytes(path, write)
    plt.close(fig)
    return path


def _grouped_bars(ax, groups: Sequence[str], series: dict[str, tuple[list, list]]) -> None:
    x = np.arange(len(groups))
    width = 0.8 / max(1, len(series))
    for i, (label, (means, stds)) in enumerate(series.items()):
        m = np.array([np.nan if v is None else 100 * v for v in means])
        err = None
        if any(s is not None for s in stds):
            err = np.array([0 if s is None else 100 * s for s in stds])
        ax.bar(x + (i - (len(series) - 1) / 2) * width, m, width, yerr=err, label=label, capsize=2)
    ax.set_xticks(x)
    ax.set_xticklabels(groups)
    ax.grid(axis="y", alpha=0.3)


def miou_regions_figure(report: dict, path: Path) -> Path:
    """mIoU over the whole image, the upper and the lower scene, a bar a model (error bars: std over seeds)."""
    keys = ("miou", "upper_miou", "lower_miou")
    fig, ax = plt.subplots(figsize=(max(5, 1.5 + 1.2 * len(report["models"])), 3.5))
    series = {name: ([m["scores"][k]["mean"] for k in keys], [m["scores"][k]["std"] for k in keys])
              for name, m in report["models"].items()}
    _grouped_bars(ax, ["whole image", "upper scene", "lower scene"], series)
    ax.set_ylabel("mIoU %")
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def per_class_figure(report: dict, path: Path) -> Path:
    """Per-class IoU (whole image), a bar a model."""
    names = report["class_names"]
    fig, ax = plt.subplots(figsize=(max(8, 0.55 * len(names) * max(1, len(report["models"])) ** 0.5), 4))
    series = {name: ([m["iou"]["all"][c]["mean"] for c in names], [m["iou"]["all"][c]["std"] for c in names])
              for name, m in report["models"].items()}
    _grouped_bars(ax, names, series)
    ax.set_xticklabels(names, rotation=60, ha="right")
    ax.set_ylabel("IoU %")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def delta_figure(report: dict, model: str, path: Path) -> Path:
    """Per-class IoU difference of ``model`` to the baseline: whole image, upper and lower scene."""
    names = report["class_names"]
    diff = report["models"][model]["iou_diff"]
    fig, ax = plt.subplots(figsize=(max(8, 0.55 * len(names)), 3.5))
    series = {region: ([diff[region][c] for c in names], [None] * len(names)) for region in ("all", "upper", "lower")}
    _grouped_bars(ax, names, series)
    ax.axhline(0, color="black", linewidth=0.8)
    ax.set_xticklabels(names, rotation=60, ha="right")
    ax.set_ylabel(f"IoU gain over {report['baseline']} (points)")
    ax.set_title(model)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def confusion_figure(confusion: Sequence[Sequence[int]], class_names: Sequence[str], title: str, path: Path) -> Path:
    """A confusion matrix with each row (ground-truth class) normalised to 100 %."""
    cm = np.asarray(confusion, np.float64)
    rows = cm.sum(axis=1, keepdims=True)
    norm = np.divide(cm, rows, out=np.zeros_like(cm), where=rows > 0) * 100
    n = len(class_names)
    fig, ax = plt.subplots(figsize=(0.42 * n + 2, 0.42 * n + 1.5))
    im = ax.imshow(norm, cmap="Blues", vmin=0, vmax=100)
    ax.set_xticks(range(n))
    ax.set_yticks(range(n))
    ax.set_xticklabels(class_names, rotation=90, fontsize=7)
    ax.set_yticklabels(class_names, fontsize=7)
    ax.set_xlabel("prediction")
    ax.set_ylabel("ground truth")
    ax.set_title(title)
    for i in range(n):
        for j in range(n):
            if norm[i, j] >= 1:
                ax.text(j, i, f"{norm[i, j]:.0f}", ha="center", va="center", fontsize=5,
                        color="white" if norm[i, j] > 50 else "black")
    fig.colorbar(im, ax=ax, fraction=0.046, label="% of the class's pixels")
    return save_figure(fig, path)


@dataclass(frozen=True)
class Panel:
    """One picture of the qualitative grid: an RGB image or label map and the lidar top line to draw."""

    title: str
    image: np.ndarray                # [H, W, 3] uint8 RGB
    top_row: np.ndarray | None = None  # [W] row of each column's top lidar return


def label_panel(title: str, train_ids: np.ndarray, top_row: np.ndarray | None) -> Panel:
    return Panel(title, colorize_train_ids(train_ids), top_row)


def depth_panels(titles: Sequence[str], depths: Sequence[np.ndarray], top_row: np.ndarray | None) -> list[Panel]:
    """Depth maps (metres, 0 = none) on one inverse-depth colour scale (magma; black = no depth)."""
    inv = [np.where(d > 0, 1.0 / np.maximum(d, 1e-6), 0.0) for d in depths]
    valid = np.concatenate([i[i > 0] for i in inv]) if inv else np.zeros(0)
    vmax = float(np.percentile(valid, 99)) if valid.size else 1.0
    cmap = plt.get_cmap("magma")
    panels = []
    for title, i in zip(titles, inv):
        rgb = (cmap(np.clip(i / vmax, 0, 1))[..., :3] * 255).astype(np.uint8)
        rgb[i == 0] = 0
        panels.append(Panel(title, rgb, top_row))
    return panels


def qualitative_figure(columns: dict[str, list[Panel]], path: Path) -> Path:
    """A grid: a column a frame (titled by its id), a row a panel (image, ground truth, predictions, depth)."""
    frames = list(columns)
    n_rows = max(len(p) for p in columns.values())
    h, w = columns[frames[0]][0].image.shape[:2]
    pw = 4.0
    ph = pw * h / w + 0.3
    fig, axes = plt.subplots(n_rows, len(frames), figsize=(pw * len(frames), ph * n_rows), squeeze=False)
    for j, fid in enumerate(frames):
        for i in range(n_rows):
            ax = axes[i][j]
            ax.axis("off")
            if i >= len(columns[fid]):
                continue
            panel = columns[fid][i]
            ax.imshow(panel.image, interpolation="nearest")
            if panel.top_row is not None:
                H = panel.image.shape[0]
                cols = np.arange(panel.top_row.size)
                ax.plot(cols, np.minimum(panel.top_row, H - 1), color="white", linewidth=0.8)
            ax.set_title(f"{fid}: {panel.title}" if i == 0 else panel.title, fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)
