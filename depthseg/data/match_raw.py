"""Match KITTI Semantics training frames to KITTI Raw through the devkit mapping and write an RGB-D dataset.

For each mapping line that names a raw frame: find image_02, image_03, the Velodyne scan and the date's
calibration; check that the semantics image and raw image_02 are the same picture; project the scan into
the left camera (and optionally the right); convert labels to train ids; write everything in the layout of
:mod:`depthseg.data.layout` with a train/val (and, with ``--ratio TRAIN:VAL:TEST``, test) split and a manifest of
every frame's provenance and checks.

The import's skeleton (staging, the map over processes, ``strict``, publish or discard, the manifest, the summary's
counts and problems) is :mod:`depthseg.data.importer`'s: an interrupted run leaves nothing half-written.
"""

from __future__ import annotations

import functools
import shutil
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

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
from depthseg.data.splits import (
    dc_val_drives,
    drive_folds,
    has_test,
    pick_test_drives,
    split_by_drive,
    split_frames_with_test,
    split_preferring,
    split_with_val_drives,
)
from depthseg.errors import DepthsegError, KittiFormatError
from depthseg.geometry.projection import project_velodyne
from depthseg.io.atomic import atomic_write_json, atomic_write_png, atomic_write_text
from depthseg.io.calibration import CAM_TO_CAM, VELO_TO_CAM, CameraCalib, read_raw_calib
from depthseg.io.depth_png import read_depth_png, write_depth_png
from depthseg.io.images import image_size, read_rgb
from depthseg.io.labels import label_ids_to_train_ids, read_semantic
from depthseg.io.mapping import MappingLine, RawFrameRef, read_train_mapping
from depthseg.io.staging import StagedDir
from depthseg.io.velodyne import read_velodyne_bin

MANIFEST_VERSION = 1
TOOL = "match-raw"

# Outcomes, in the order the summary lists them.
MATCHED = "matched"
EMPTY = "empty_mapping"
MISSING = "missing_raw"
MISMATCH = "image_mismatch"
BAD = "bad_file"
OUTCOME_TITLES = {
    MATCHED: "matched",
    EMPTY: "empty mapping line",
    MISSING: "missing raw files",
    MISMATCH: "image mismatch",
    BAD: "bad files",
}


@dataclass(frozen=True)
class MatchOptions:
    """Inputs and options of one match-raw run (paths as given by the user).

    ``ratio`` is ``(train, val)`` or ``(train, val, test)`` parts; ``val_drives`` and ``test_drives`` name the
    validation and test drives exactly (empty: chosen by ``split_by`` and ``ratio``)."""

    semantics: Path
    raw: Path
    mapping: Path
    out: Path
    seed: int = 0
    split_by: str = "drive"
    ratio: tuple[int, ...] = (6, 1)
    depth_annotated: Path | None = None
    dense_depth: Path | None = None
    right_lidar: bool = False
    overwrite: bool = False
    workers: int = 1
    strict: bool = False
    max_image_diff: float = 2.0
    min_x: float = 0.0
    val_drives: tuple[str, ...] = ()
    folds: int = 0
    test_drives: tuple[str, ...] = ()


@dataclass
class FrameRecord:
    """What happened to one mapping line: the manifest's entry for it."""

    id: str
    mapping_line: int
    raw: dict[str, str] | None
    outcome: str
    reason: str | None = None
    checks: dict[str, Any] = field(default_factory=dict)
    split: str | None = None


def semantics_training_dir(semantics: Path) -> Path:
    """Accept either the ``data_semantics`` root or its ``training`` folder."""
    for candidate in (semantics / "training", semantics):
        if (candidate / "image_2").is_dir():
            return candidate
    raise DepthsegError(f"{semantics}: no image_2 folder here or in training/ (expected KITTI data_semantics)")


@functools.lru_cache(maxsize=64)
def _calib_for_date(date_dir: str) -> CameraCalib:
    return read_raw_calib(date_dir)


def _require(path: Path, what: str) -> Path:
    if not path.is_file():
        raise FrameError(MISSING, f"{path}: {what} not found")
    return path


def groundtruth_path(root: Path, ref: RawFrameRef) -> Path | None:
    """KITTI Depth Completion layout: ``<root>/{train,val}/<drive>/proj_depth/groundtruth/image_02/<frame>.png``."""
    for split in ("train", "val"):
        p = root / split / ref.drive / "proj_depth" / "groundtruth" / "image_02" / f"{ref.frame}.png"
        if p.is_file():
            return p
    return None


def dense_path(root: Path, ref: RawFrameRef) -> Path | None:
    """Synthetic world layout: ``<root>/<drive>/image_02/<frame>.png``."""
    p = root / ref.drive / "image_02" / f"{ref.frame}.png"
    return p if p.is_file() else None


# The optional ground truth kinds: folder in the dataset -> (match-raw flag, where a frame's map is in its input).
GROUND_TRUTH = {"groundtruth": ("--depth-annotated", groundtruth_path), "dense": ("--dense-depth", dense_path)}


def check_optional_depth(path: Path | None, what: str, size: tuple[int, int], checks: dict[str, Any]) -> Path | None:
    """Validate an optional per-frame depth map (16-bit, the image's size) and record it in ``checks``."""
    checks[what] = path is not None
    if path is not None:
        d = read_depth_png(path)
        if image_size(d) != size:
            raise FrameError(BAD, f"{path}: {what} size {image_size(d)} differs from image {size}")
        checks[f"{what}_pixels"] = int((d > 0).sum())
    return path


def match_frame(line: MappingLine, opts: MatchOptions, staging: Path) -> FrameRecord:
    """Match one mapping line and write its files into ``staging``; never raises for bad input."""
    ref = line.ref
    record = FrameRecord(line.image_id, line.index + 1, asdict(ref) if ref else None, MATCHED)
    if line.error:
        record.outcome, record.reason = BAD, line.error
        return record
    if ref is None:
        record.outcome = EMPTY
        return record
    try:
        record.checks = _match_and_write(line, opts, staging)
    except FrameError as p:
        record.outcome, record.reason = p.outcome, p.reason
    except KittiFormatError as e:
        record.outcome, record.reason = BAD, str(e)
    return record


def _match_and_write(line: MappingLine, opts: MatchOptions, staging: Path) -> dict[str, Any]:
    ref, fid = line.ref, line.image_id
    sem_dir = semantics_training_dir(opts.semantics)
    sem_image_path = sem_dir / "image_2" / f"{fid}.png"
    label_path = sem_dir / "semantic" / f"{fid}.png"
    if not sem_image_path.is_file():
        raise FrameError(BAD, f"{sem_image_path}: semantics image not found")
    if not label_path.is_file():
        raise FrameError(BAD, f"{label_path}: semantics label not found")

    date_dir = opts.raw / ref.date
    drive_dir = date_dir / ref.drive
    left_path = _require(drive_dir / "image_02" / "data" / f"{ref.frame}.png", "raw image_02 frame")
    right_path = _require(drive_dir / "image_03" / "data" / f"{ref.frame}.png", "raw image_03 frame")
    bin_path = _require(drive_dir / "velodyne_points" / "data" / f"{ref.frame}.bin", "Velodyne scan")
    _require(date_dir / CAM_TO_CAM, "calibration")
    _require(date_dir / VELO_TO_CAM, "calibration")

    calib = _calib_for_date(str(date_dir))
    sem_image = read_rgb(sem_image_path)
    left = read_rgb(left_path)
    right = read_rgb(right_path)
    size = image_size(left)
    checks: dict[str, Any] = {"image_size": list(size)}
    if image_size(sem_image) != size:
        raise FrameError(
            MISMATCH, f"{sem_image_path}: size {image_size(sem_image)} differs from raw {left_path} {size}")
    mad = float(np.abs(sem_image.astype(np.int16) - left.astype(np.int16)).mean())
    checks["mean_abs_diff"] = round(mad, 4)
    if mad > opts.max_image_diff:
        raise FrameError(
            MISMATCH, f"{sem_image_path}: mean absolute difference {mad:.2f} to raw {left_path} exceeds "
                      f"{opts.max_image_diff} (not the same picture)")
    if image_size(right) != size:
        raise FrameError(BAD, f"{right_path}: size {image_size(right)} differs from image_02 {size}")
    if calib.image_size is not None and calib.image_size != size:
        raise FrameError(
            BAD, f"{date_dir / CAM_TO_CAM}: S_rect_02 says {calib.image_size} but {left_path} is {size}")

    label_ids = read_semantic(label_path)
    if image_size(label_ids) != size:
        raise FrameError(BAD, f"{label_path}: label size {image_size(label_ids)} differs from image {size}")

    points = read_velodyne_bin(bin_path)
    depth = project_velodyne(points, calib, size, camera=2, min_x=opts.min_x)
    valid_rows = np.flatnonzero((depth > 0).any(axis=1))
    if not valid_rows.size:
        raise FrameError(BAD, f"{bin_path}: none of its {points.shape[0]} points lands in the {size[0]}x{size[1]} "
                              f"image (wrong calibration or scan?)")
    checks.update(
        lidar_points=int(points.shape[0]),
        lidar_pixels=int((depth > 0).sum()),
        lidar_rows=[int(valid_rows[0]), int(valid_rows[-1])],
    )
    gt_file = dense_file = None
    if opts.depth_annotated is not None:
        gt_file = check_optional_depth(groundtruth_path(opts.depth_annotated, ref), "groundtruth", size, checks)
    if opts.dense_depth is not None:
        dense_file = check_optional_depth(dense_path(opts.dense_depth, ref), "dense", size, checks)

    out = DatasetLayout(staging)
    shutil.copyfile(sem_image_path, out.image_2(fid))
    shutil.copyfile(right_path, out.image_3(fid))
    write_depth_png(out.velodyne_raw(fid), depth)
    atomic_write_png(out.semantic(fid), label_ids_to_train_ids(label_ids))
    if opts.right_lidar:
        write_depth_png(out.velodyne_raw(fid, right=True), project_velodyne(points, calib, size, 3, opts.min_x))
    if gt_file is not None:
        shutil.copyfile(gt_file, out.groundtruth(fid))
    if dense_file is not None:
        shutil.copyfile(dense_file, out.dense(fid))
    source = FrameSource(ref.date, ref.drive, ref.frame, {"calib_dir": str(date_dir), "velodyne": str(bin_path)})
    atomic_write_json(out.calib(fid), FrameCalib.from_camera(calib, size, source).to_dict())
    return checks


def _folders(opts: MatchOptions) -> list[str]:
    subs = ["image_2", "image_3", "velodyne_raw", "semantic", "calib", "splits"]
    subs += ["velodyne_raw_right"] * opts.right_lidar + ["groundtruth"] * (opts.depth_annotated is not None)
    return subs + ["dense"] * (opts.dense_depth is not None)


def _drive_groups(records: list[FrameRecord]) -> dict[str, list[str]]:
    groups: dict[str, list[str]] = defaultdict(list)
    for r in records:
        if r.outcome == MATCHED:
            groups[r.raw["drive"]].append(r.id)
    return dict(groups)


def _check_named_drives(flag: str, drives: tuple[str, ...], opts: MatchOptions, lines: list[MappingLine]) -> None:
    if opts.split_by == "frame":
        what = "validation" if flag == "--val-drives" else "test"
        raise DepthsegError(f"{flag} names the {what} drives itself; it does not combine with --split-by frame")
    known = {ln.ref.drive for ln in lines if ln.ref is not None}
    unknown = [d for d in drives if d not in known]
    if unknown:
        raise DepthsegError(f"{flag} {', '.join(unknown)}: no line of {opts.mapping} names "
                            f"{'this drive' if len(unknown) == 1 else 'these drives'}")


def check_split_options(opts: MatchOptions, lines: list[MappingLine]) -> None:
    """Refuse split options that cannot work, before any frame is matched."""
    if opts.split_by not in ("drive", "frame", "dc"):
        raise DepthsegError(f"--split-by {opts.split_by!r}: expected 'drive', 'frame' or 'dc'")
    if opts.val_drives:
        if opts.split_by != "drive":
            raise DepthsegError(f"--val-drives names the validation drives itself; it does not combine with "
                                f"--split-by {opts.split_by}")
        _check_named_drives("--val-drives", opts.val_drives, opts, lines)
    if opts.test_drives:
        _check_named_drives("--test-drives", opts.test_drives, opts, lines)
        if has_test(opts.ratio):
            raise DepthsegError(f"--test-drives names the test drives itself; give --ratio TRAIN:VAL, not "
                                f"{':'.join(map(str, opts.ratio))}")
        both = sorted(set(opts.test_drives) & set(opts.val_drives))
        if both:
            raise DepthsegError(f"--test-drives {', '.join(both)}: also named by --val-drives (a drive is in one "
                                f"split)")
    if opts.split_by == "dc":
        dc_val_drives(opts.depth_annotated)
    if opts.folds == 1 or opts.folds < 0:
        raise DepthsegError(f"--folds {opts.folds}: needs at least 2 folds (0 = none)")


def _test_drives(groups: dict[str, list[str]], opts: MatchOptions) -> list[str]:
    """The test drives: named by ``--test-drives``, else drawn first from whole drives for a three-part ratio
    (never a ``--val-drives`` drive nor, with ``--split-by dc``, a Depth Completion validation drive)."""
    if opts.test_drives:
        return list(opts.test_drives)
    if not has_test(opts.ratio):
        return []
    if opts.val_drives:
        exclude, keep = list(opts.val_drives), 1
    elif opts.split_by == "dc":
        exclude = [d for d in dc_val_drives(opts.depth_annotated) if groups.get(d)]
        keep = 1 if exclude or opts.ratio[1] == 0 else 2
    else:
        exclude, keep = [], 2 if opts.ratio[1] > 0 else 1
    return pick_test_drives(groups, opts.ratio, opts.seed, exclude, keep)


def _check_three_splits(opts: MatchOptions, train: list[str], val: list[str], test: list[str]) -> None:
    """With a test split, every split the options ask for must hold a frame (a clear error, not a silent gap)."""
    if opts.test_drives and not test:
        raise DepthsegError(f"--test-drives {', '.join(opts.test_drives)}: no matched frame comes from "
                            f"{'this drive' if len(opts.test_drives) == 1 else 'these drives'}")
    if not (test or has_test(opts.ratio)):
        return
    asked = {"train": train, "val": val, "test": test}
    if not (opts.val_drives or opts.ratio[1] > 0):
        del asked["val"]  # --ratio TRAIN:0:TEST asks for no val frames
    empty = [name for name, ids in asked.items() if not ids]
    if empty:
        unit = "frames" if opts.split_by == "frame" else "drives with matched frames"
        which = f"the {' and '.join(empty)} split{'s' * (len(empty) > 1)}"
        raise DepthsegError(f"--ratio {':'.join(map(str, opts.ratio))}: {which} would be empty (train {len(train)}, "
                            f"val {len(val)}, test {len(test)} frames); {len(asked)} splits need more {unit}")


def _assign_splits(records: list[FrameRecord], opts: MatchOptions) -> tuple[list[str], list[str], list[str]]:
    matched = [r for r in records if r.outcome == MATCHED]
    groups = _drive_groups(records)
    if opts.split_by == "frame":
        train, val, test = split_frames_with_test([r.id for r in matched], opts.ratio, opts.seed)
    else:
        test_drives = set(_test_drives(groups, opts))
        test = sorted(f for d in test_drives for f in groups.get(d, ()))
        rest = {d: ids for d, ids in groups.items() if d not in test_drives}
        total = len(matched)
        if opts.val_drives:
            train, val = split_with_val_drives(rest, opts.val_drives)
        elif opts.split_by == "dc":
            train, val = split_preferring(rest, dc_val_drives(opts.depth_annotated), opts.ratio, opts.seed, total)
        else:
            train, val = split_by_drive(rest, opts.ratio, opts.seed, total)
    _check_three_splits(opts, train, val, test)
    which = {i: "train" for i in train} | {i: "val" for i in val} | {i: "test" for i in test}
    for r in matched:
        r.split = which[r.id]
    return train, val, test


def _write_ids(path: Path, ids: Iterable[str]) -> None:
    atomic_write_text(path, "".join(f"{i}\n" for i in ids))


def fold_groups(records: list[FrameRecord], train: Sequence[str], test: Sequence[str]) -> dict[str, list[str]]:
    """The frames ``--folds`` partitions, by drive: drive name -> its sorted frame ids.

    With a test split these are the training frames only: ``fold_<k>/val`` is then the training frames of fold k's
    drives and ``fold_<k>/train`` the other training frames, so a depth network trained on ``fold_<k>/train``
    has seen neither fold k's drives nor a val or test drive, and can give fold k's frames out-of-fold depth
    (cross-fitting). Without one, every frame (train and val) as before.
    """
    groups = _drive_groups(records)
    if not test:
        return groups
    kept = set(train)
    return {d: sorted(f for f in ids if f in kept) for d, ids in groups.items() if any(f in kept for f in ids)}


def write_splits(layout: DatasetLayout, records: list[FrameRecord], train: list[str], val: list[str],
                 opts: MatchOptions, test: Sequence[str] = ()) -> dict[str, Any]:
    """``splits/{train,val}.txt``, ``splits/val_drives.txt`` (every held-out drive: those with a val or a test
    frame), with a test split ``splits/test.txt`` and ``splits/test_drives.txt``, and, with ``--folds K``,
    ``splits/fold_<k>/{train,val,val_drives}.txt`` (:func:`fold_groups`); returns the manifest's split entry."""
    _write_ids(layout.split_file("train"), train)
    _write_ids(layout.split_file("val"), val)
    drive_of = {r.id: r.raw["drive"] for r in records if r.outcome == MATCHED}
    test_drives = sorted({drive_of[i] for i in test})
    held_out = sorted({drive_of[i] for i in val} | set(test_drives))
    _write_ids(layout.val_drives_file, held_out)
    entry: dict[str, Any] = {"val_drives": held_out}
    if test:
        _write_ids(layout.split_file("test"), test)
        _write_ids(layout.test_drives_file, test_drives)
        entry["test_drives"] = test_drives
    if opts.split_by == "dc":
        entry["dc_val_drives"] = dc_val_drives(opts.depth_annotated)
    if opts.folds:
        groups = fold_groups(records, train, test)
        folds = drive_folds(groups, opts.folds, opts.seed, what="training drive(s)" if test else "drive(s)")
        entry["folds_over"] = "train" if test else "train+val"
        entry["folds"] = []
        for k, drives in enumerate(folds):
            fold_train, fold_val = split_with_val_drives(groups, drives)
            _write_ids(layout.fold_split_file(k, "train"), fold_train)
            _write_ids(layout.fold_split_file(k, "val"), fold_val)
            _write_ids(layout.fold_split_file(k, "val_drives"), drives)
            entry["folds"].append({"val_drives": drives, "train": len(fold_train), "val": len(fold_val)})
    return entry


def match_raw(opts: MatchOptions, argv: Iterable[str] | None = None) -> Manifest:
    """Run the whole match and publish ``opts.out``.

    Returns:
        the manifest (also written to ``OUT/manifest.json``).

    Raises:
        DepthsegError: unusable inputs (missing mapping, non-empty OUT without overwrite, nothing matched) or,
            with ``opts.strict``, the first frame that could not be matched.
    """
    lines = read_train_mapping(opts.mapping)
    check_split_options(opts, lines)
    semantics_training_dir(opts.semantics)
    if not opts.raw.is_dir():
        raise DepthsegError(f"{opts.raw}: KITTI raw folder not found")
    for flag, folder in (("--depth-annotated", opts.depth_annotated), ("--dense-depth", opts.dense_depth)):
        if folder is not None and not folder.is_dir():
            raise DepthsegError(f"{folder}: {flag} folder not found")
    staged = StagedDir(opts.out, opts.overwrite, marker=MANIFEST, tool=TOOL)
    with Import(staged, _folders(opts)) as imp:
        records = imp.map(match_frame, lines, opts, ok=(MATCHED, EMPTY), strict=opts.strict,
                          stop=lambda r: f"{r.id} (mapping line {r.mapping_line}): {r.reason}",
                          workers=opts.workers, chunksize=4)
        if not any(r.outcome == MATCHED for r in records):
            raise DepthsegError(f"{opts.mapping}: no frame could be matched to {opts.raw}" + first_problem(records))
        train, val, test = _assign_splits(records, opts)
        split_entry = write_splits(DatasetLayout(imp.path), records, train, val, opts, test)
        manifest = _manifest(records, opts, train, val, test, argv)
        manifest["splits"] = split_entry
        manifest["replaced"] = imp.publish(manifest)
    return manifest


def _manifest(records, opts, train, val, test, argv) -> Manifest:
    counts = count_outcomes(records, OUTCOME_TITLES)
    options = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(opts).items()}
    options["ratio"] = ":".join(str(p) for p in opts.ratio)
    summary = {"mapping_lines": len(records), **counts, "train": len(train), "val": len(val)}
    if test:
        summary["test"] = len(test)
    return {
        "version": MANIFEST_VERSION,
        "created": created_now(),
        "command": list(argv) if argv is not None else None,
        "options": options,
        "summary": summary,
        "frames": [asdict(r) for r in records],
    }


def format_summary(manifest: Manifest, max_problems: int = 20) -> str:
    """Human-readable summary: counts per outcome, the split, and each problem's one-line reason."""
    s = manifest["summary"]
    opts = manifest["options"]
    lines = [f"match-raw: {s['mapping_lines']} mapping lines -> {opts['out']}", *outcome_lines(s, OUTCOME_TITLES)]
    ratio = f"{s['train'] / s['val']:.2f}:1" if s["val"] else "no val frames"
    how = f"--val-drives ({len(opts['val_drives'])} named)" if opts.get("val_drives") else \
        f"{opts['split_by']} (seed {opts['seed']}, asked {opts['ratio']})"
    if opts.get("test_drives"):
        how += f", --test-drives ({len(opts['test_drives'])} named)"
    counts = f"train {s['train']}, val {s['val']}"
    if "test" in s:
        counts += f", test {s['test']}"
        ratio = f"{s['train'] / s['val']:.2f}:1:{s['test'] / s['val']:.2f}" if s["val"] else "no val frames"
    lines.append(f"  split by {how}: {counts} ({ratio})")
    splits = manifest.get("splits", {})
    if splits.get("test_drives"):
        lines.append(f"  held-out drives (val and test, {len(splits['val_drives'])}, in splits/val_drives.txt; keep "
                     f"them out of any depth network's training data): {', '.join(splits['val_drives'])}")
        lines.append(f"  test drives ({len(splits['test_drives'])}, in splits/test_drives.txt): "
                     f"{', '.join(splits['test_drives'])}")
    elif splits.get("val_drives"):
        lines.append(f"  val drives ({len(splits['val_drives'])}, in splits/val_drives.txt; keep them out of any "
                     f"depth network's training data): {', '.join(splits['val_drives'])}")
    for k, fold in enumerate(splits.get("folds", [])):
        lines.append(f"  fold_{k}: train {fold['train']}, val {fold['val']} ({len(fold['val_drives'])} drives)")
    if splits.get("folds") and splits.get("folds_over") == "train":
        lines.append("  the folds split the train drives only (each fold's train never holds its val drives, nor a "
                     "val or test drive)")
    if not s["val"]:
        drives = {f["raw"]["drive"] for f in manifest["frames"] if f["outcome"] == MATCHED}
        if opts["ratio"].split(":")[1] == "0":
            why = f" (--ratio {opts['ratio']} asks for none)"
        elif opts["split_by"] == "drive" and len(drives) == 1:
            why = " (all matched frames come from one drive; try --split-by frame)"
        else:
            why = " (too few matched frames for the ratio)"
        lines.append("  warning: the val split is empty" + why)
    lines += replaced_line(manifest)
    mads = [f["checks"]["mean_abs_diff"] for f in manifest["frames"] if "mean_abs_diff" in f["checks"]]
    if mads:
        lines.append(f"  semantics vs raw image_02 mean |difference| over matched frames: max {max(mads):.3f} "
                     f"(0..255 scale)")
    lines += problem_lines(manifest["frames"], (MATCHED, EMPTY), OUTCOME_TITLES, max_problems)
    return "\n".join(lines)
