"""The confidence summary of ``depthseg evaluate-depth`` for sources that write a confidence map (SCADC).

For every scored source with a ``depth/<name>-confidence/`` folder (:mod:`depthseg.depth.scadc_source`), over the
scored frames, pooled over pixels:

* ``mean``, ``std``: of M_lidar over every pixel (a constant map, like the released checkpoint's, has std 0);
* ``mean_lower``, ``mean_upper``: its mean in the lower and upper scene (:mod:`depthseg.geometry.regions`);
* ``mean_on_lidar``: its mean on lidar pixels, where the guide M_g is 1, and ``mae_guide_on_lidar`` = mean
  ``|M_lidar - M_g|`` there (agreement with the guide where the guide is certain);
* ``mae_guide``: mean ``|M_lidar - M_g|`` over every pixel, M_g with the paper's sigma (0.85 px).

It prints a table, writes the numbers to ``confidence.json`` beside ``metrics.json`` and one figure a source
(``confidence_<name>.png``: the first frame's M_lidar above its M_g, and the histogram over all frames).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from depthseg.data.layout import DatasetLayout
from depthseg.depth.scadc_source import confidence_folder, decode_confidence
from depthseg.geometry.regions import upper_scene_mask
from depthseg.io.depth_png import read_depth_png
from depthseg.io.images import read_png_unchanged

GUIDE_SIGMA = 0.85


def guide_map(sparse: np.ndarray, sigma: float = GUIDE_SIGMA) -> np.ndarray:
    """M_g of a sparse map (numpy twin of :func:`scadc.losses.guide_confidence`): the lidar mask filtered with a
    3x3 Gaussian whose centre is 1, clipped at 1."""
    d2 = np.array([[2.0, 1.0, 2.0], [1.0, 0.0, 1.0], [2.0, 1.0, 2.0]])
    kernel = np.exp(-d2 / (2 * sigma * sigma)).astype(np.float32)
    g = cv2.filter2D((sparse > 0).astype(np.float32), -1, kernel, borderType=cv2.BORDER_CONSTANT)
    return np.minimum(g, 1.0)


def _summary(layout: DatasetLayout, name: str, frame_ids: Sequence[str]) -> tuple[dict[str, float], np.ndarray]:
    sums = dict.fromkeys(("s1", "s2", "n", "lo", "lo_n", "up", "up_n", "li", "li_n", "li_err", "err"), 0.0)
    hist = np.zeros(20)
    for fid in frame_ids:
        conf = decode_confidence(read_png_unchanged(layout.root / "depth" / confidence_folder(name) / f"{fid}.png"))
        sparse = read_depth_png(layout.velodyne_raw(fid))
        upper, lidar, guide = upper_scene_mask(sparse), sparse > 0, guide_map(sparse)
        c = conf.astype(np.float64)
        sums["s1"] += c.sum()
        sums["s2"] += (c * c).sum()
        sums["n"] += c.size
        sums["lo"] += c[~upper].sum()
        sums["lo_n"] += (~upper).sum()
        sums["up"] += c[upper].sum()
        sums["up_n"] += upper.sum()
        sums["li"] += c[lidar].sum()
        sums["li_n"] += lidar.sum()
        sums["li_err"] += np.abs(c[lidar] - 1.0).sum()
        sums["err"] += np.abs(c - guide).sum()
        hist += np.histogram(c, bins=20, range=(0.0, 1.0))[0]
    n = max(sums["n"], 1.0)
    mean = sums["s1"] / n
    out = {
        "mean": mean, "std": float(np.sqrt(max(sums["s2"] / n - mean * mean, 0.0))),
        "mean_lower": sums["lo"] / max(sums["lo_n"], 1.0), "mean_upper": sums["up"] / max(sums["up_n"], 1.0),
        "mean_on_lidar": sums["li"] / max(sums["li_n"], 1.0),
        "mae_guide_on_lidar": sums["li_err"] / max(sums["li_n"], 1.0), "mae_guide": sums["err"] / n,
    }
    return {k: float(v) for k, v in out.items()}, hist


def _figure(path: Path, name: str, conf: np.ndarray, guide: np.ndarray, hist: np.ndarray) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from depthseg.io.atomic import atomic_write_bytes

    fig, axes = plt.subplots(3, 1, figsize=(10, 8), gridspec_kw={"height_ratios": [1, 1, 0.8]})
    for ax, img, title in ((axes[0], conf, f"{name}: M_lidar"), (axes[1], guide, f"M_g (sigma {GUIDE_SIGMA})")):
        ax.imshow(img, vmin=0, vmax=1, cmap="viridis")
        ax.set_title(title)
        ax.axis("off")
    axes[2].bar(np.linspace(0.025, 0.975, 20), hist / max(hist.sum(), 1), width=0.045)
    axes[2].set_xlabel("M_lidar")
    axes[2].set_ylabel("share of pixels")
    fig.tight_layout()
    atomic_write_bytes(path, lambda f: fig.savefig(f, format="png", dpi=80))
    plt.close(fig)


def report_confidence(layout: DatasetLayout, sources: Sequence[str], frame_ids: Sequence[str],
                      out: Path | None = None) -> dict[str, dict[str, float]]:
    """Print the summary of every source in ``sources`` that has confidence maps; write its figure into ``out``.

    Returns:
        ``{source: {"mean": ..., "std": ..., ...}}``, empty when no source has confidence maps.
    """
    result: dict[str, dict[str, float]] = {}
    for name in sources:
        folder = layout.root / "depth" / confidence_folder(name)
        ids = [f for f in frame_ids if (folder / f"{f}.png").is_file()]
        if not ids:
            continue
        result[name], hist = _summary(layout, name, ids)
        if out is not None:
            conf = decode_confidence(read_png_unchanged(folder / f"{ids[0]}.png"))
            _figure(out / f"confidence_{name}.png", name, conf, guide_map(read_depth_png(layout.velodyne_raw(ids[0]))),
                    hist)
    if result and out is not None:
        from depthseg.io.atomic import atomic_write_json

        atomic_write_json(out / "confidence.json", {"frames": len(frame_ids), "guide_sigma": GUIDE_SIGMA,
                                                    "sources": result})
    if result:
        keys = list(next(iter(result.values())))
        print("\n[confidence] M_lidar (0 = stereo, 1 = lidar); M_g = 1 on lidar pixels")
        print(f"{'source':12s}" + "".join(f"{k:>20s}" for k in keys))
        for name, row in result.items():
            print(f"{name:12s}" + "".join(f"{row[k]:20.4f}" for k in keys))
    return result
