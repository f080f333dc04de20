"""Run a depth source over a dataset: ``OUT/depth/<source>/<id>.png`` for every frame (``depthseg depth``).

A folder holds the maps of one setting only. Its ``source.json`` (the source's :meth:`DepthSource.config` plus
``depthseg_version``) is written or checked **before** the first map:

* a record with the same settings: maps that exist are kept (unless ``overwrite``), the others written;
* a record with other settings: refused, or with ``overwrite`` every map of the folder (every split) is removed
  first and the new record written, so the folder never mixes settings;
* maps but no record (a tool older than this rule, or files put there by hand): refused, or with ``overwrite``
  every map is removed first, since their settings are unknown;
* neither maps nor a record (a fresh folder, or a run that failed before its first map): the record is written.

A record without maps (a run that failed before its first map) is simply replaced. ``depthseg_version`` is the
version that started the folder; it is provenance, not a setting, and is not compared.
"""

from __future__ import annotations

import json
import multiprocessing
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
from tqdm import tqdm

import depthseg
from depthseg.data.layout import SPLITS, DatasetLayout
from depthseg.depth.frame import load_frame
from depthseg.depth.source import DepthSource, check_folder_name
from depthseg.errors import DepthsegError, require_file
from depthseg.io.atomic import atomic_write_json
from depthseg.io.depth_png import write_depth_png

SOURCE_RECORD = "source.json"
VERSION_KEY = "depthseg_version"  # in the record for provenance; not a setting (it is not compared)


def dataset_frames(layout: DatasetLayout, split: str = "all") -> list[str]:
    """Frame ids of one split, or of every split (``"all"``, in split order, each id once).

    Raises:
        DepthsegError: a named split is missing or empty; with ``"all"``, no split lists a frame.
    """
    if split != "all":
        return layout.read_split(split)
    ids: dict[str, None] = {}
    for name in SPLITS:
        try:
            ids.update(dict.fromkeys(layout.read_split(name)))
        except DepthsegError:  # a missing or empty split adds nothing here
            continue
    if not ids:
        raise DepthsegError(f"{layout.root / 'splits'}: no frame in any split (is {layout.root} a match-raw output?)")
    return list(ids)


@dataclass(frozen=True)
class GenerateSummary:
    """What :func:`write_depth_maps` did."""

    folder: Path
    written: int
    skipped: int


def source_record(source: DepthSource) -> dict:
    """What ``source.json`` holds: the source's settings and the package version (as read back from JSON)."""
    return json.loads(json.dumps({**source.config(), VERSION_KEY: depthseg.__version__}))


def _settings(record: dict) -> dict:
    return {k: v for k, v in record.items() if k != VERSION_KEY}


def _read_record(path: Path) -> dict:
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DepthsegError(f"{path}: not a valid source record ({e}; use --overwrite to replace the folder's "
                            f"maps)") from None
    if not isinstance(record, dict):
        raise DepthsegError(f"{path}: not a valid source record (use --overwrite to replace the folder's maps)")
    return record


def _maps(folder: Path) -> list[Path]:
    return sorted(folder.glob("*.png")) if folder.is_dir() else []


def prepare_folder(folder: Path, source: DepthSource, overwrite: bool) -> None:
    """Make ``folder`` hold the maps of ``source``'s settings only, and write its record (see the module doc).

    Called before the first map is written, so an interrupted run leaves a folder whose record tells what its
    maps are.

    Raises:
        DepthsegError: the folder holds maps of other (or unknown) settings and ``overwrite`` is off.
    """
    path = folder / SOURCE_RECORD
    record = source_record(source)
    maps = _maps(folder)
    if path.is_file():
        try:
            old = _settings(_read_record(path))
        except DepthsegError:
            if maps and not overwrite:
                raise
            old = None
        if old == _settings(record):
            return  # the record keeps the version that started the folder
        if maps and not overwrite:
            raise DepthsegError(f"{path}: maps there were made with other settings {old} "
                                f"(use --overwrite to replace them)")
    elif maps and not overwrite:
        raise DepthsegError(f"{folder}: holds {len(maps)} depth map(s) but no {SOURCE_RECORD}, so their settings are "
                            f"unknown (use --overwrite to replace them)")
    for m in maps:  # other or unknown settings, and --overwrite: the folder starts empty
        m.unlink()
    atomic_write_json(path, record)


def _one(root: Path, source: DepthSource, frame_id: str) -> str:
    layout = DatasetLayout(root)
    frame = load_frame(layout, frame_id, inputs=source.requires, right=source.needs_right_image,
                       lidar=source.needs_lidar)
    write_depth_png(layout.depth(source.name, frame_id), source(frame))
    source.write_extras(layout, frame_id)
    return frame_id


def _init_worker() -> None:
    cv2.setNumThreads(1)  # one process per core; OpenCV's own threads would oversubscribe


def _run(root: Path, source: DepthSource, ids: list[str], workers: int) -> Iterator[str]:
    if workers <= 1:
        for fid in ids:
            yield _one(root, source, fid)
        return
    # spawn, not fork: a fork taken while OpenCV's thread pool is busy can deadlock the child
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_init_worker)
    try:
        yield from pool.map(_one, [root] * len(ids), [source] * len(ids), ids, chunksize=2)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def write_depth_maps(layout: DatasetLayout, source: DepthSource, frame_ids: Sequence[str], *, workers: int = 1,
                     overwrite: bool = False, progress: bool = True) -> GenerateSummary:
    """Write the source's map of every frame to ``OUT/depth/<source.name>/<id>.png`` (atomic writes).

    Frames whose map exists are skipped unless ``overwrite``. Before any work, every map the source
    ``requires`` is checked, so a missing input stops the run at once with its file name; then the folder's
    ``source.json`` is checked and written (:func:`prepare_folder`): with ``overwrite``, maps of other settings
    are removed from the folder, those of every frame, not only of ``frame_ids``.

    Args:
        layout: the dataset.
        source: the depth source.
        frame_ids: frames to process.
        workers: worker processes (1 = in this process).
        overwrite: recompute maps that exist; replace a folder made with other settings.
        progress: show a tqdm progress bar.

    Raises:
        DepthsegError: a missing input, image or calibration, an invalid folder name, or maps made with other
            (or unknown) settings in the folder.
    """
    check_folder_name(source.name, f"source {source.kind!r}: output folder")
    for name in source.requires:
        for fid in frame_ids:
            require_file(layout.depth(name, fid), f"input depth map of source {name!r} needed by {source.name!r}",
                         hint=f"run `depthseg depth --source {name}` first")
    folder = layout.root / "depth" / source.name
    fresh = not folder.exists()
    prepare_folder(folder, source, overwrite)
    todo = [f for f in frame_ids if overwrite or not layout.depth(source.name, f).is_file()]
    bar = tqdm(_run(layout.root, source, todo, workers), total=len(todo), desc=f"depth {source.name}",
               unit="frame", disable=None if progress else True)
    try:
        for _ in bar:
            pass
    except BaseException:
        if fresh and not _maps(folder):  # a run that failed before its first map leaves no folder behind
            (folder / SOURCE_RECORD).unlink(missing_ok=True)
            try:
                folder.rmdir()
            except OSError:  # something else was put there meanwhile: leave it
                pass
        raise
    return GenerateSummary(folder=folder, written=len(todo), skipped=len(frame_ids) - len(todo))
