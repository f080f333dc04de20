"""Turn KITTI Depth Completion (or the synthetic world's copy of it) into the dataset layout ``match-raw`` writes.

Frames are those of ``data_depth_velodyne/{train,val}/<drive>/proj_depth/velodyne_raw/image_02/<frame>.png``
(and of ``data_depth_annotated``, which must list the same); each becomes the dataset id ``<drive>_<frame>``, e.g.
``2011_09_26_drive_0001_sync_0000000005``:

* ``velodyne_raw/`` and ``groundtruth/`` from Depth Completion (``velodyne_raw_right/`` from its ``image_03`` with
  ``right_lidar``), ``dense/`` from ``dense_depth/<drive>/image_02/<frame>.png`` when given (the synthetic world);
* ``image_2/``, ``image_3/`` from KITTI raw, ``calib/<id>.json`` from the raw date's calibration;
* ``splits/{train,val}.txt`` from Depth Completion's own train/val, ``splits/val_drives.txt``, ``manifest.json``.

With a selection (``depth_selection/val_selection_cropped``), its 1,000 cropped frames form ``val`` instead of
Depth Completion's full val drives: image, sparse map and ground truth from the selection, K from its
``intrinsics/`` (checked against the raw calibration shifted by the crop), the right image cropped from raw
(frames of camera 3 have none). Their ids are ``<drive>_<frame>`` (camera 2) and ``<drive>_<frame>_image_03``.

KITTI's bytes are never duplicated by default: files are hard-linked, or symlinked (absolute) where a hard link is
impossible (another file system); ``copy`` copies. Files are checked by their PNG headers (16-bit depth, 8-bit
images, one size a frame) rather than decoded, which keeps a run over 86k frames to file-system work. Bad input is
handled by the importers' one skeleton (:mod:`depthseg.data.importer`): a frame that fails gets an outcome and a
one-line reason in the manifest and the summary, ``strict`` stops at the first, the output is staged and published
whole, and ``overwrite`` replaces only an earlier dataset.
"""

from __future__ import annotations

import functools
import json
import os
import re
import shutil
from collections import Counter
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from depthseg.data.calib import FrameCalib, FrameSource
from depthseg.data.importer import (
    MANIFEST,
    FrameError,
    Import,
    Manifest,
    count_outcomes,
    created_now,
    first_problem,
    outcome_lines,
    problem_lines,
    replaced_line,
)
from depthseg.data.layout import DatasetLayout
from depthseg.errors import DepthsegError, KittiFormatError
from depthseg.io.atomic import atomic_write_text
from depthseg.io.calibration import CAM_TO_CAM, VELO_TO_CAM, CameraCalib, read_raw_calib
from depthseg.io.depth_png import read_depth_png, write_depth_png
from depthseg.io.images import read_png_unchanged
from depthseg.io.png_header import check_depth_png, check_rgb_png
from depthseg.io.staging import StagedDir

MANIFEST_VERSION = 1
TOOL = "import-dc"

IMPORTED = "imported"
MISSING = "missing_files"
BAD = "bad_file"
OUTCOME_TITLES = {IMPORTED: "imported", MISSING: "missing files", BAD: "bad files"}
LINK_MODES = ("link", "copy")

_DRIVE = re.compile(r"^(\d{4}_\d{2}_\d{2})_drive_\d{4}_sync$")
_FRAME = re.compile(r"^\d{10}$")
_SELECTION = re.compile(r"^(?P<drive>\d{4}_\d{2}_\d{2}_drive_\d{4}_sync)_image_(?P<frame>\d{10})_image_0(?P<cam>[23])$")


@dataclass(frozen=True)
class ImportOptions:
    """Inputs and options of one import-dc run (paths as given)."""

    velodyne: Path
    annotated: Path
    raw: Path
    out: Path
    selection: Path | None = None
    dense_depth: Path | None = None
    right_lidar: bool = False
    link: str = "link"
    overwrite: bool = False
    workers: int = 1
    strict: bool = False
    holdout_drives: tuple[str, ...] = ()


@dataclass(frozen=True)
class FrameTask:
    """One frame to import: ``camera`` 2 or 3; ``selection`` holds its selection files' stem (selection frames)."""

    id: str
    split: str
    drive: str
    frame: str
    camera: int = 2
    selection: str | None = None


@dataclass
class FrameRecord:
    """The manifest's entry for one frame."""

    id: str
    split: str
    raw: dict[str, str]
    outcome: str = IMPORTED
    reason: str | None = None
    checks: dict[str, Any] = field(default_factory=dict)
    files: dict[str, str] = field(default_factory=dict)


def frame_id(drive: str, frame: str, camera: int = 2) -> str:
    """``2011_09_26_drive_0001_sync_0000000005`` (camera 2) or ``..._0000000005_image_03``."""
    return f"{drive}_{frame}" + ("" if camera == 2 else f"_image_0{camera}")


def _dc_map(root: Path, split: str, drive: str, kind: str, camera: int, frame: str) -> Path:
    return root / split / drive / "proj_depth" / kind / f"image_0{camera}" / f"{frame}.png"


def _raw_image(opts: ImportOptions, drive: str, camera: int, frame: str) -> Path:
    return opts.raw / drive[:10] / drive / f"image_0{camera}" / "data" / f"{frame}.png"


def _selection_file(selection: Path, kind: str, stem: str) -> Path:
    drive, frame, cam = _SELECTION.match(stem).group("drive", "frame", "cam")
    name = {"image": "image", "velodyne_raw": "velodyne_raw", "groundtruth_depth": "groundtruth_depth",
            "intrinsics": "image"}[kind]
    ext = ".txt" if kind == "intrinsics" else ".png"
    return selection / kind / f"{drive}_{name}_{frame}_image_0{cam}{ext}"


def _require(path: Path, what: str) -> Path:
    if not path.is_file():
        raise FrameError(MISSING, f"{path}: {what} not found")
    return path


@functools.lru_cache(maxsize=64)
def _calib(date_dir: str) -> CameraCalib:
    return read_raw_calib(date_dir)


def _dc_frames(root: Path, kind: str, splits: Iterable[str]) -> list[tuple[str, str, str]]:
    """(split, drive, frame) of every ``image_02`` map of a Depth Completion folder (``kind``: velodyne_raw or
    groundtruth); folders that are not drives are skipped."""
    out = []
    for split in splits:
        base = root / split
        if not base.is_dir():
            continue
        for drive_dir in sorted(base.iterdir()):
            if not _DRIVE.match(drive_dir.name):
                continue
            folder = drive_dir / "proj_depth" / kind / "image_02"
            for p in sorted(folder.glob("*.png")) if folder.is_dir() else []:
                if _FRAME.match(p.stem):
                    out.append((split, drive_dir.name, p.stem))
    return out


def plan_frames(opts: ImportOptions) -> tuple[list[FrameTask], list[FrameRecord]]:
    """The frames to import and the records of those that cannot be (one side of Depth Completion missing).

    Raises:
        DepthsegError: an input folder is missing, or no frame is found at all.
    """
    for flag, folder in (("--velodyne", opts.velodyne), ("--annotated", opts.annotated), ("--raw", opts.raw),
                         ("--selection", opts.selection), ("--dense-depth", opts.dense_depth)):
        if folder is not None and not folder.is_dir():
            raise DepthsegError(f"{folder}: {flag} folder not found")
    splits = ("train",) if opts.selection is not None else ("train", "val")
    velo = set(_dc_frames(opts.velodyne, "velodyne_raw", splits))
    gt = set(_dc_frames(opts.annotated, "groundtruth", splits))
    tasks, missing = [], []
    for split, drive, frame in sorted(velo | gt):
        fid = frame_id(drive, frame)
        if (split, drive, frame) not in gt:
            path = _dc_map(opts.annotated, split, drive, "groundtruth", 2, frame)
            missing.append(FrameRecord(fid, split, _raw(drive, frame), MISSING, f"{path}: ground truth not found "
                                                                              f"(the sparse map exists)"))
        elif (split, drive, frame) not in velo:
            path = _dc_map(opts.velodyne, split, drive, "velodyne_raw", 2, frame)
            missing.append(FrameRecord(fid, split, _raw(drive, frame), MISSING, f"{path}: sparse map not found "
                                                                              f"(the ground truth exists)"))
        else:
            tasks.append(FrameTask(fid, split, drive, frame))
    if opts.selection is not None:
        train_drives = {t.drive for t in tasks} | {r.raw["drive"] for r in missing}
        images = opts.selection / "image"
        if not images.is_dir():
            raise DepthsegError(f"{images}: not found (is {opts.selection} depth_selection/val_selection_cropped?)")
        for p in sorted(images.glob("*.png")):
            m = _SELECTION.match(p.stem)
            if m is None:
                missing.append(FrameRecord(p.stem, "val", {}, BAD, f"{p}: name is not <drive>_image_<frame>_image_0X"))
                continue
            cam = int(m["cam"])
            fid = frame_id(m["drive"], m["frame"], cam)
            if m["drive"] in train_drives:
                missing.append(FrameRecord(fid, "val", _raw(m["drive"], m["frame"]), BAD,
                                           f"{p}: drive {m['drive']} is a Depth Completion train drive too (a "
                                           f"validation frame must not come from a training drive)"))
                continue
            tasks.append(FrameTask(fid, "val", m["drive"], m["frame"], cam, p.stem))
    if not tasks and not missing:
        where = f"{opts.velodyne}/{{{','.join(splits)}}}/<drive>/proj_depth/velodyne_raw/image_02/"
        raise DepthsegError(f"no frame found: {where} holds no map (is {opts.velodyne} data_depth_velodyne?)")
    return tasks, missing


def _raw(drive: str, frame: str) -> dict[str, str]:
    return {"date": drive[:10], "drive": drive, "frame": frame}


def _place(src: Path, dst: Path, mode: str) -> str:
    """Put ``src`` at ``dst``: ``hardlink`` (falling back to an absolute ``symlink``) or ``copy``; returns which."""
    if mode == "copy":
        shutil.copyfile(src, dst)
        return "copy"
    try:
        os.link(src, dst)
        return "hardlink"
    except FileExistsError:
        raise
    except OSError:  # another file system, or one without hard links
        os.symlink(src.resolve(), dst)
        return "symlink"


def import_frame(task: FrameTask, opts: ImportOptions, staging: Path) -> FrameRecord:
    """Check and import one frame into ``staging``; never raises for bad input."""
    record = FrameRecord(task.id, task.split, _raw(task.drive, task.frame))
    written: list[Path] = []
    try:
        if task.selection is None:
            record.checks, record.files = _import_dc_frame(task, opts, staging, written)
        else:
            record.checks, record.files = _import_selection_frame(task, opts, staging, written)
    except (FrameError, KittiFormatError, PermissionError) as e:
        if isinstance(e, FrameError):
            record.outcome, record.reason = e.outcome, e.reason
        elif isinstance(e, PermissionError):
            record.outcome, record.reason = BAD, f"{e.filename}: {e.strerror}"
        else:
            record.outcome, record.reason = BAD, str(e)
        for p in written:  # a frame is in the dataset whole or not at all
            p.unlink(missing_ok=True)
    return record


def _common(task: FrameTask, opts: ImportOptions) -> tuple[Path, CameraCalib, tuple[int, int]]:
    date_dir = opts.raw / task.drive[:10]
    _require(date_dir / CAM_TO_CAM, "calibration")
    _require(date_dir / VELO_TO_CAM, "calibration")
    left = _require(_raw_image(opts, task.drive, task.camera, task.frame), f"raw image_0{task.camera} frame")
    size = check_rgb_png(left).size
    calib = _calib(str(date_dir))
    if calib.image_size is not None and calib.image_size != size:
        raise FrameError(BAD, f"{date_dir / CAM_TO_CAM}: S_rect_02 says {calib.image_size} but {left} is {size}")
    return left, calib, size


def _import_dc_frame(task: FrameTask, opts: ImportOptions, staging: Path, written: list[Path]):
    left, calib, size = _common(task, opts)
    right = _require(_raw_image(opts, task.drive, 3, task.frame), "raw image_03 frame")
    check_rgb_png(right, size)
    sparse = _dc_map(opts.velodyne, task.split, task.drive, "velodyne_raw", 2, task.frame)
    gt = _dc_map(opts.annotated, task.split, task.drive, "groundtruth", 2, task.frame)
    check_depth_png(sparse, size)
    check_depth_png(gt, size)
    sources = {"image_2": left, "image_3": right, "velodyne_raw": sparse, "groundtruth": gt}
    if opts.right_lidar:
        sources["velodyne_raw_right"] = _checked_depth(
            _dc_map(opts.velodyne, task.split, task.drive, "velodyne_raw", 3, task.frame), "right sparse map", size)
    checks: dict[str, Any] = {"image_size": list(size)}
    if opts.dense_depth is not None:
        dense = opts.dense_depth / task.drive / "image_02" / f"{task.frame}.png"
        checks["dense"] = dense.is_file()
        if dense.is_file():
            sources["dense"] = _checked_depth(dense, "dense ground truth", size)
    out = DatasetLayout(staging)
    files = {}
    for kind, src in sources.items():
        dst = staging / kind / f"{task.id}.png"
        files[kind] = _place(src, dst, "copy" if opts.link == "copy" else "link")
        written.append(dst)
    source = FrameSource(task.drive[:10], task.drive, task.frame, {"calib_dir": str(opts.raw / task.drive[:10])})
    _write_calib(out.calib(task.id), FrameCalib.from_camera(calib, size, source), written)
    return checks, files


def _checked_depth(path: Path, what: str, size: tuple[int, int]) -> Path:
    """``path``, once it exists and is a 16-bit depth PNG of ``size``."""
    _require(path, what)
    check_depth_png(path, size)
    return path


def _write_calib(path: Path, calib: FrameCalib, written: list[Path]) -> None:
    # the staged folder is published whole, so a plain write suffices here (no fsync per frame over 86k frames)
    path.write_text(json.dumps(calib.to_dict(), indent=2) + "\n", encoding="utf-8")
    written.append(path)


def read_intrinsics(path: Path) -> np.ndarray:
    """A selection's ``intrinsics/*.txt``: 9 numbers, row-major K."""
    try:
        values = [float(v) for v in path.read_text(encoding="utf-8").split()]
    except (UnicodeDecodeError, ValueError):
        raise KittiFormatError(path, "intrinsics are not 9 numbers") from None
    if len(values) != 9:
        raise KittiFormatError(path, f"intrinsics need 9 numbers (row-major K), got {len(values)}")
    return np.array(values).reshape(3, 3)


def _crop_png(src: Path, dst: Path, left: int, top: int, width: int, height: int) -> None:
    image = read_png_unchanged(src)
    crop = np.ascontiguousarray(image[top:top + height, left:left + width])
    ok, buf = cv2.imencode(".png", crop)
    if not ok:
        raise FrameError(BAD, f"{src}: could not encode its crop")
    dst.write_bytes(buf.tobytes())


def _import_selection_frame(task: FrameTask, opts: ImportOptions, staging: Path, written: list[Path]):
    sel, stem, cam = opts.selection, task.selection, task.camera
    image = _require(_selection_file(sel, "image", stem), "selection image")
    sparse = _require(_selection_file(sel, "velodyne_raw", stem), "selection sparse map")
    gt = _require(_selection_file(sel, "groundtruth_depth", stem), "selection ground truth")
    intrinsics = _require(_selection_file(sel, "intrinsics", stem), "selection intrinsics")
    crop_size = check_rgb_png(image).size
    check_depth_png(sparse, crop_size)
    check_depth_png(gt, crop_size)
    _, calib, size = _common(task, opts)
    w, h = crop_size
    if w > size[0] or h > size[1]:
        raise FrameError(BAD, f"{image}: size {crop_size} is larger than the raw frame's {size}")
    left, top = (size[0] - w) // 2, size[1] - h  # KITTI's bottom-centre crop
    full = FrameCalib.from_camera(calib, size)
    if cam == 3:  # the frame's own camera is camera 3: its projection is P2 of the record, and it has no right image
        full = FrameCalib(K=full.P3[:, :3], baseline=full.baseline, image_size=size, P2=full.P3, P3=None,
                          R_rect=full.R_rect, velo_to_cam=full.velo_to_cam)
    cropped = full.crop(left, top, w, h)
    K = read_intrinsics(intrinsics)
    diff = float(np.abs(K - cropped.K).max())
    if diff > 0.01:
        raise FrameError(BAD, f"{intrinsics}: K differs from the raw calibration cropped at ({left}, {top}) by up to "
                              f"{diff:.3f} px (another crop or another date's calibration?)")
    out = DatasetLayout(staging)
    mode = "copy" if opts.link == "copy" else "link"
    files = {"image_2": _place(image, out.image_2(task.id), mode)}
    written.append(out.image_2(task.id))
    for kind, src in (("velodyne_raw", sparse), ("groundtruth", gt)):
        dst = staging / kind / f"{task.id}.png"
        files[kind] = _place(src, dst, mode)
        written.append(dst)
    checks: dict[str, Any] = {"image_size": [w, h], "raw_size": list(size), "crop": [left, top],
                              "intrinsics_max_diff_px": round(diff, 6)}
    if cam == 2:
        right = _require(_raw_image(opts, task.drive, 3, task.frame), "raw image_03 frame")
        check_rgb_png(right, size)
        _crop_png(right, out.image_3(task.id), left, top, w, h)
        written.append(out.image_3(task.id))
        files["image_3"] = "cropped"
    if opts.dense_depth is not None and cam == 2:
        dense = opts.dense_depth / task.drive / "image_02" / f"{task.frame}.png"
        checks["dense"] = dense.is_file()
        if dense.is_file():
            check_depth_png(dense, size)
            write_depth_png(out.dense(task.id), read_depth_png(dense)[top:top + h, left:left + w])
            written.append(out.dense(task.id))
            files["dense"] = "cropped"
    source = FrameSource(task.drive[:10], task.drive, task.frame,
                         {"camera": f"image_0{cam}", "selection": stem, "intrinsics": str(intrinsics),
                          "crop": [left, top, w, h], "calib_dir": str(opts.raw / task.drive[:10])})
    calib_record = FrameCalib(K=K, baseline=cropped.baseline, image_size=(w, h), P2=cropped.P2, P3=cropped.P3,
                              R_rect=cropped.R_rect, velo_to_cam=cropped.velo_to_cam, source=source)
    _write_calib(out.calib(task.id), calib_record, written)
    return checks, files


def _folders(opts: ImportOptions) -> list[str]:
    subs = ["image_2", "image_3", "velodyne_raw", "groundtruth", "calib", "splits"]
    return subs + ["velodyne_raw_right"] * opts.right_lidar + ["dense"] * (opts.dense_depth is not None)


def import_dc(opts: ImportOptions, argv: Iterable[str] | None = None) -> Manifest:
    """Import the whole of Depth Completion (see the module doc) and publish ``opts.out``.

    Returns:
        the manifest (also written to ``OUT/manifest.json``).

    Raises:
        DepthsegError: unusable inputs (a missing folder, no frame, non-empty OUT without overwrite, nothing
            imported) or, with ``opts.strict``, the first frame that could not be imported.
    """
    if opts.link not in LINK_MODES:
        raise DepthsegError(f"link mode {opts.link!r}: expected one of {', '.join(LINK_MODES)}")
    tasks, records = plan_frames(opts)
    if opts.strict and records:
        raise DepthsegError(f"{records[0].id}: {records[0].reason}")
    with Import(StagedDir(opts.out, opts.overwrite, marker=MANIFEST, tool=TOOL), _folders(opts)) as imp:
        records += imp.map(import_frame, tasks, opts, ok=(IMPORTED,), strict=opts.strict, workers=opts.workers,
                           chunksize=16)
        records.sort(key=lambda r: (r.split, r.id))
        imported = [r for r in records if r.outcome == IMPORTED]
        if not imported:
            raise DepthsegError(f"{opts.velodyne}: no frame could be imported" + first_problem(records))
        layout = DatasetLayout(imp.path)
        splits = {s: [r.id for r in imported if r.split == s] for s in ("train", "val")}
        for s, ids in splits.items():
            atomic_write_text(layout.split_file(s), "".join(f"{i}\n" for i in ids))
        # held-out drives (e.g. a segmentation dataset's validation drives) join the list train-depth excludes
        val_drives = sorted({r.raw["drive"] for r in imported if r.split == "val"} | set(opts.holdout_drives))
        atomic_write_text(layout.val_drives_file, "".join(f"{d}\n" for d in val_drives))
        manifest = _manifest(records, opts, splits, val_drives, argv)
        manifest["replaced"] = imp.publish(manifest)
    return manifest


def _manifest(records, opts, splits, val_drives, argv) -> Manifest:
    files = Counter(mode for r in records for mode in r.files.values())
    return {
        "version": MANIFEST_VERSION,
        "tool": TOOL,
        "created": created_now(),
        "command": list(argv) if argv is not None else None,
        "options": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(opts).items()},
        "summary": {"frames": len(records), **count_outcomes(records, OUTCOME_TITLES),
                    "train": len(splits["train"]), "val": len(splits["val"]), "files": dict(sorted(files.items()))},
        "splits": {"val_drives": val_drives, "val_from": "selection" if opts.selection else "depth completion val"},
        "frames": [asdict(r) for r in records],
    }


def format_summary(manifest: Manifest, max_problems: int = 20) -> str:
    """Counts per outcome, the split, how files were placed, and each problem's one-line reason."""
    s, opts = manifest["summary"], manifest["options"]
    lines = [f"import-dc: {s['frames']} frames -> {opts['out']}", *outcome_lines(s, OUTCOME_TITLES, width=6)]
    lines.append(f"  split from {manifest['splits']['val_from']}: train {s['train']}, val {s['val']} "
                 f"({len(manifest['splits']['val_drives'])} val drives in splits/val_drives.txt)")
    lines.append("  files: " + ", ".join(f"{n} {mode}" for mode, n in s["files"].items()))
    lines += replaced_line(manifest)
    lines += problem_lines(manifest["frames"], (IMPORTED,), OUTCOME_TITLES, max_problems)
    return "\n".join(lines)
