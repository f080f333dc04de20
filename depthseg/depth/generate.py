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
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

import depthseg
from depthseg.data.layout import SPLITS, DatasetLayout
from depthseg.depth.frame import load_frame
from depthseg.depth.source import DepthSource, check_folder_name
from depthseg.errors import DepthsegError, require_file
from depthseg.io.atomic import atomic_create_json, atomic_write_json
from depthseg.io.depth_png import write_depth_png
from depthseg.parallel import process_map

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


def prepare_folder(folder: Path, source: DepthSource, overwrite: bool, sharded: bool = False) -> None:
    """Make ``folder`` hold the maps of ``source``'s settings only, and write its record (see the module doc).

    Called before the first map is written, so an interrupted run leaves a folder whose record tells what its
    maps are. A new record is created exclusively, so of several runs starting on one new folder exactly one
    writes it and the others check it. With ``sharded`` (one of several ``--shard`` runs that may be working on
    the folder now) a record of other settings is never replaced and no map is ever removed, even with
    ``overwrite``: a shard cannot know whether another shard has just written them.

    Raises:
        DepthsegError: the folder holds maps of other (or unknown) settings and ``overwrite`` is off (or
            ``sharded``).
    """
    path = folder / SOURCE_RECORD
    record = source_record(source)
    maps = _maps(folder)  # before the record: a run writes its record before its first map
    if not path.is_file() and not maps and atomic_create_json(path, record):
        return
    if path.is_file():
        try:
            old = _settings(_read_record(path))
        except DepthsegError:
            if (maps or sharded) and not (overwrite and not sharded):
                raise
            old = None
        if old == _settings(record):
            return  # the record keeps the version that started the folder
        if sharded:
            raise DepthsegError(f"{path}: the folder's maps are of other settings {old}; --shard never replaces "
                                f"them (shards would race to empty the folder): run once without --shard "
                                f"(--overwrite) or use another source name")
        if maps and not overwrite:
            raise DepthsegError(f"{path}: maps there were made with other settings {old} "
                                f"(use --overwrite to replace them)")
    elif maps and (sharded or not overwrite):
        raise DepthsegError(f"{folder}: holds {len(maps)} depth map(s) but no {SOURCE_RECORD}, so their settings are "
                            f"unknown (use --overwrite{' in a run without --shard' if sharded else ''} to replace "
                            f"them)")
    for m in maps:  # other or unknown settings, and --overwrite: the folder starts empty
        m.unlink()
    atomic_write_json(path, record)


def _batch(root: Path, source: DepthSource, frame_ids: list[str]) -> list[str]:
    layout = DatasetLayout(root)
    frames = [load_frame(layout, fid, inputs=source.requires, right=source.needs_right_image,
                         lidar=source.needs_lidar) for fid in frame_ids]
    for fid, depth in zip(frame_ids, source.run_batch(frames), strict=True):
        write_depth_png(layout.depth(source.name, fid), depth)
        source.write_extras(layout, fid)  # of the frame just written (sources with side outputs batch 1 frame)
    return frame_ids


def _run(root: Path, source: DepthSource, ids: list[str], workers: int) -> Iterator[list[str]]:
    """Batches of ``source.batch_size`` frames (the last one shorter) over the workers."""
    size = max(1, source.batch_size)
    batches = [ids[i:i + size] for i in range(0, len(ids), size)]
    n = len(batches)
    return process_map(_batch, [root] * n, [source] * n, batches, workers=workers, chunksize=2 if size == 1 else 1)


def write_depth_maps(layout: DatasetLayout, source: DepthSource, frame_ids: Sequence[str], *, workers: int = 1,
                     overwrite: bool = False, progress: bool = True, sharded: bool = False) -> GenerateSummary:
    """Write the source's map of every frame to ``OUT/depth/<source.name>/<id>.png`` (atomic writes).

    Frames whose map exists are skipped unless ``overwrite``. Before any work, every map the source
    ``requires`` is checked, so a missing input stops the run at once with its file name; then the folder's
    ``source.json`` is checked and written (:func:`prepare_folder`): with ``overwrite``, maps of other settings
    are removed from the folder, those of every frame, not only of ``frame_ids``; then the source's
    :meth:`~depthseg.depth.source.DepthSource.plan` sees the frames to compute.

    Args:
        layout: the dataset.
        source: the depth source.
        frame_ids: frames to process.
        workers: worker processes (1 = in this process).
        overwrite: recompute maps that exist; replace a folder made with other settings.
        progress: show a tqdm progress bar.
        sharded: ``frame_ids`` is one shard of several runs that may write the folder at the same time
            (``--shard``): see :func:`prepare_folder`; a shard that fails leaves the record in place.

    Raises:
        DepthsegError: a missing input, image or calibration, an invalid folder name, or maps made with other
            (or unknown) settings in the folder.
    """
    check_folder_name(source.name, f"source {source.kind!r}: output folder")
    source.bind(layout)
    for name in source.requires:
        for fid in frame_ids:
            require_file(layout.depth(name, fid), f"input depth map of source {name!r} needed by {source.name!r}",
                         hint=f"run `depthseg depth --source {name}` first")
    folder = layout.root / "depth" / source.name
    fresh = not folder.exists()
    prepare_folder(folder, source, overwrite, sharded=sharded)
    todo = [f for f in frame_ids if overwrite or not layout.depth(source.name, f).is_file()]
    try:
        source.plan(layout, todo)
        with tqdm(total=len(todo), desc=f"depth {source.name}", unit="frame",
                  disable=None if progress else True) as bar:
            for done in _run(layout.root, source, todo, workers):
                bar.update(len(done))
    except BaseException:
        if fresh and not sharded and not _maps(folder):  # a run failing before its first map leaves no folder
            (folder / SOURCE_RECORD).unlink(missing_ok=True)
            try:
                folder.rmdir()
            except OSError:  # something else was put there meanwhile: leave it
                pass
        raise
    return GenerateSummary(folder=folder, written=len(todo), skipped=len(frame_ids) - len(todo))
