"""``depthseg import-cityscapes``: Cityscapes (RGB-D) in the dataset layout, for pretraining as the SSMA authors did.

Reads, per split (``train``, ``val``) and city::

    ROOT/leftImg8bit/<split>/<city>/<city>_<seq>_<frame>_leftImg8bit.png   left image
    ROOT/gtFine/<split>/<city>/<stem>_gtFine_labelIds.png                   Cityscapes label ids
    ROOT/disparity/<split>/<city>/<stem>_disparity.png                      uint16, d = (p - 1) / 256, p = 0 invalid
    ROOT/camera/<split>/<city>/<stem>_camera.json                           intrinsic fx fy u0 v0, extrinsic baseline

and writes the layout of :mod:`depthseg.data.layout` with ``<id>`` = ``<city>_<seq>_<frame>``:
``image_2/`` (RGB), ``semantic/`` (train ids from the label ids, 255 ignore), ``calib/`` (K, baseline, image size,
source), ``depth/cityscapes/`` (depth = baseline * fx / d, KITTI depth PNG; depth beyond
``max_depth`` dropped, as is common practice at 300 m) with a ``source.json`` like an external source's,
``splits/{train,val}.txt`` and ``manifest.json``. The camera height (the camera JSON's ``extrinsic.z``) is kept in
the calibration's ``source`` record (``camera_height``), for ``depth.hha_camera_height``. ``--width`` resizes
everything (image bilinear, labels and depth nearest, K scaled), e.g. 1024 for half resolution. The importers'
skeleton (:mod:`depthseg.data.importer`) stages the output and publishes it in one rename; an existing output is
replaced only with ``overwrite``. The import is strict: the first frame with a missing or bad file stops it, naming
the file, and nothing is published.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

import depthseg
from depthseg.data.importer import MANIFEST, Import
from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_json, atomic_write_png, atomic_write_text
from depthseg.io.depth_png import write_depth_png
from depthseg.io.images import read_png_unchanged, read_rgb
from depthseg.io.labels import label_ids_to_train_ids, read_semantic
from depthseg.io.staging import StagedDir

#: the depth source folder the import writes (``data.depth_source: cityscapes`` in a config)
DEPTH_SOURCE = "cityscapes"
SPLITS = ("train", "val")
TOOL = "import-cityscapes"
IMPORTED = "imported"
BAD = "bad_file"
_STEM = re.compile(r"^(?P<stem>[a-z_]+_\d{6}_\d{6})_leftImg8bit\.png$")


@dataclass(frozen=True)
class CityscapesFrame:
    """Paths of one Cityscapes frame."""

    split: str
    city: str
    stem: str
    image: Path
    label: Path
    disparity: Path
    camera: Path


def find_frames(root: Path, split: str) -> list[CityscapesFrame]:
    """Every frame of a split that has an image, in city and name order.

    Raises:
        DepthsegError: the split folder is missing.
    """
    images = root / "leftImg8bit" / split
    if not images.is_dir():
        raise DepthsegError(f"{images}: not found (is {root} a Cityscapes root with leftImg8bit/, gtFine/, "
                            f"disparity/ and camera/?)")
    frames = []
    for city_dir in sorted(p for p in images.iterdir() if p.is_dir()):
        for path in sorted(city_dir.iterdir()):
            m = _STEM.match(path.name)
            if not m:
                continue
            stem, city = m["stem"], city_dir.name
            frames.append(CityscapesFrame(
                split, city, stem, path,
                root / "gtFine" / split / city / f"{stem}_gtFine_labelIds.png",
                root / "disparity" / split / city / f"{stem}_disparity.png",
                root / "camera" / split / city / f"{stem}_camera.json"))
    return frames


@dataclass(frozen=True)
class FrameOptions:
    """What every frame's import needs: ``width`` (0 = keep) and ``max_depth`` (metres)."""

    width: int
    max_depth: float


@dataclass
class FrameRecord:
    """One frame's import: the manifest's entry (``id``, ``split``, ``city``, ``image``) and its outcome."""

    id: str
    split: str
    city: str
    image: str
    outcome: str = IMPORTED
    reason: str | None = None

    def manifest_entry(self) -> dict[str, str]:
        return {"id": self.id, "split": self.split, "city": self.city, "image": self.image}


def read_camera(path: Path) -> tuple[np.ndarray, float, float]:
    """``(K [3, 3], baseline metres, camera height metres)`` from a Cityscapes camera JSON."""
    try:
        cam = json.loads(path.read_text(encoding="utf-8"))
        i, e = cam["intrinsic"], cam["extrinsic"]
        K = np.array([[i["fx"], 0.0, i["u0"]], [0.0, i["fy"], i["v0"]], [0.0, 0.0, 1.0]], np.float64)
        return K, float(e["baseline"]), float(e.get("z", 0.0))
    except FileNotFoundError:
        raise DepthsegError(f"{path}: camera file not found") from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise DepthsegError(f"{path}: not a Cityscapes camera file (needs intrinsic fx, fy, u0, v0 and "
                            f"extrinsic baseline; {type(e).__name__}: {e})") from None


def disparity_depth(path: Path, focal: float, baseline: float, max_depth: float) -> np.ndarray:
    """``[H, W] float32`` metres from a Cityscapes disparity PNG (0 = invalid or beyond ``max_depth``)."""
    raw = read_png_unchanged(path)
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise DepthsegError(f"{path}: Cityscapes disparity must be a one-channel uint16 PNG, got {raw.dtype} "
                            f"{raw.shape}")
    p = raw.astype(np.float32)
    d = (p - 1.0) / 256.0
    valid = (p > 0) & (d > 0)
    depth = np.divide(np.float32(focal * baseline), d, out=np.zeros_like(d), where=valid)
    depth[depth > max_depth] = 0.0
    return depth


def _resize(image: np.ndarray, width: int, nearest: bool) -> np.ndarray:
    h, w = image.shape[:2]
    height = round(h * width / w)
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_NEAREST if nearest else cv2.INTER_AREA)


def import_cityscapes(root: str | Path, out: str | Path, splits: Sequence[str] = SPLITS, width: int = 0,
                      max_depth: float = 300.0, limit: int = 0, overwrite: bool = False,
                      progress: bool = True) -> dict[str, int]:
    """Write Cityscapes' ``splits`` in the dataset layout (see the module doc).

    Args:
        root: the Cityscapes root. out: the new dataset folder. width: resize to this width (0 = keep 2048).
        max_depth: metres; farther depth is dropped. limit: at most this many frames a split (0 = all).
        overwrite: replace an earlier import (a folder holding its ``manifest.json``).

    Returns:
        frames written per split.

    Raises:
        DepthsegError: a missing split folder, or a frame whose label, disparity or camera file is missing or bad
            (the message names the file); nothing is published then.
    """
    root, out = Path(root), Path(out)
    for split in splits:
        if split not in SPLITS:
            raise DepthsegError(f"split {split!r}: Cityscapes splits with labels are {', '.join(SPLITS)}")
    plan = {split: find_frames(root, split) for split in splits}
    for split, frames in plan.items():
        if limit:
            plan[split] = frames[:limit]
        if not plan[split]:
            raise DepthsegError(f"{root / 'leftImg8bit' / split}: no *_leftImg8bit.png frames")
    options = FrameOptions(width, max_depth)
    folders = ("image_2", "semantic", "calib", "splits", f"depth/{DEPTH_SOURCE}")
    with Import(StagedDir(out, overwrite, marker=MANIFEST, tool=TOOL), folders) as imp:
        atomic_write_json(imp.path / "depth" / DEPTH_SOURCE / "source.json", {
            "kind": "cityscapes", "directory": str(root / "disparity"), "map_kind": "disparity",
            "conversion": "depth = baseline * fx / ((p - 1) / 256), p > 0", "max_depth_m": max_depth,
            "width": width, "depthseg_version": depthseg.__version__})
        records: list[FrameRecord] = []
        counts = {}
        for split, frames in plan.items():
            done = imp.map(import_frame, frames, options, ok=(IMPORTED,), strict=True, stop=lambda r: r.reason,
                           desc=f"{TOOL} {split}", progress=progress)
            atomic_write_text(imp.path / "splits" / f"{split}.txt", "".join(f"{r.id}\n" for r in done))
            counts[split] = len(done)
            records += done
        imp.publish({"tool": TOOL, "version": 1, "root": str(root), "width": width, "max_depth_m": max_depth,
                     "depth_source": DEPTH_SOURCE, "frames": [r.manifest_entry() for r in records]})
    return counts


def import_frame(f: CityscapesFrame, options: FrameOptions, stage: Path) -> FrameRecord:
    """Import one frame into ``stage``; a missing or bad file gives the record its outcome and reason."""
    record = FrameRecord(f.stem, f.split, f.city, str(f.image))
    try:
        _write_frame(stage, f, options.width, options.max_depth)
    except DepthsegError as e:
        record.outcome, record.reason = BAD, str(e)
    return record


def _write_frame(stage: Path, f: CityscapesFrame, width: int, max_depth: float) -> str:
    for path, what in ((f.label, "gtFine label ids"), (f.disparity, "disparity"), (f.camera, "camera")):
        if not path.is_file():
            raise DepthsegError(f"{path}: {what} not found for {f.image.name}")
    K, baseline, height = read_camera(f.camera)
    rgb = read_rgb(f.image)
    train_ids = label_ids_to_train_ids(read_semantic(f.label))
    depth = disparity_depth(f.disparity, K[0, 0], baseline, max_depth)
    for path, array in ((f.label, train_ids), (f.disparity, depth)):
        if array.shape != rgb.shape[:2]:
            raise DepthsegError(f"{path}: size {array.shape[1]}x{array.shape[0]} differs from the image's "
                                f"{rgb.shape[1]}x{rgb.shape[0]}")
    if width and width != rgb.shape[1]:
        h0, w0 = rgb.shape[:2]
        rgb, train_ids, depth = _resize(rgb, width, False), _resize(train_ids, width, True), _resize(depth, width, True)
        sx, sy = rgb.shape[1] / w0, rgb.shape[0] / h0
        K = K.copy()
        K[0, 0] *= sx
        K[1, 1] *= sy
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5  # pixel centres
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    frame_id = f.stem
    atomic_write_png(stage / "image_2" / f"{frame_id}.png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    atomic_write_png(stage / "semantic" / f"{frame_id}.png", train_ids)
    write_depth_png(stage / "depth" / DEPTH_SOURCE / f"{frame_id}.png", depth)
    atomic_write_json(stage / "calib" / f"{frame_id}.json", {
        "K": K.tolist(), "baseline": baseline, "image_size": [int(rgb.shape[1]), int(rgb.shape[0])],
        "source": {"dataset": "cityscapes", "split": f.split, "city": f.city, "image": f.image.name,
                   "camera_height": height}})
    return frame_id
