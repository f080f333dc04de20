"""The qualitative grid's pictures, read back from the dataset and the evaluation folders.

An evaluation's ``metrics.json`` names its dataset (``data``) and depth source (``depth``), and with
``--save-predictions`` its folder holds ``pred/<id>.png``; from these the grid shows, for a few frames, the image,
the ground truth, each model's prediction and each depth map a model used, with the lidar's top line drawn.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from depthseg.data.layout import DatasetLayout
from depthseg.errors import DepthsegError
from depthseg.geometry.regions import top_lidar_row
from depthseg.io.depth_png import read_depth_png
from depthseg.io.images import read_rgb
from depthseg.report.evaluations import ModelGroup
from depthseg.report.figures import Panel, depth_panels, label_panel
from depthseg.segmentation.evaluate import read_train_ids


def pick_frames(frames: Sequence[str], count: int) -> list[str]:
    """``count`` frames spread evenly over the list (different drives rather than neighbours)."""
    if count <= 0 or not frames:
        return []
    if count >= len(frames):
        return list(frames)
    idx = np.linspace(0, len(frames) - 1, count).round().astype(int)
    return [frames[i] for i in dict.fromkeys(idx.tolist())]


def grid_columns(groups: Sequence[ModelGroup], frame_ids: Sequence[str]) -> tuple[dict[str, list[Panel]], list[str]]:
    """Panels per frame, and notes on what is left out (models without saved predictions).

    Raises:
        DepthsegError: the dataset or a file the grid needs is missing.
    """
    notes: list[str] = []
    first = groups[0].first.metrics
    if not first.get("data"):
        raise DepthsegError(f"{groups[0].first.folder}/metrics.json names no dataset")
    layout = DatasetLayout(first["data"])
    with_preds = []
    for g in groups:
        e = g.first
        if e.metrics.get("predictions"):
            with_preds.append(g)
        else:
            notes.append(f"`{g.model}` has no saved predictions ({e.folder} was evaluated without "
                         f"--save-predictions): left out of the examples")
    sources = list(dict.fromkeys(g.first.metrics["depth"] for g in groups if g.first.metrics.get("depth")))
    columns: dict[str, list[Panel]] = {}
    for fid in frame_ids:
        lidar = layout.velodyne_raw(fid)
        top = top_lidar_row(read_depth_png(lidar)) if lidar.is_file() else None
        panels = [Panel("image", read_rgb(layout.image_2(fid)), top),
                  label_panel("ground truth", read_train_ids(layout.semantic(fid)), top)]
        for g in with_preds:
            e = g.first
            pred = read_train_ids(e.folder / e.metrics["predictions"] / f"{fid}.png")
            title = g.model if len(g.runs) == 1 else f"{g.model} ({e.name})"
            panels.append(label_panel(title, pred, top))
        panels += depth_panels([f"depth: {s}" for s in sources],
                               [read_depth_png(layout.depth(s, fid)) for s in sources], top)
        columns[fid] = panels
    return columns, notes
