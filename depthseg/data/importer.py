"""The skeleton every dataset import shares: ``match-raw`` (:mod:`.match_raw`), ``import-dc`` (:mod:`.import_dc`)
and ``import-cityscapes`` (:mod:`.cityscapes`) supply the work of one frame, :class:`Import` does the rest.

1. **Stage**: the output is built in a hidden sibling folder (the tool's :class:`depthseg.io.staging.StagedDir`: an
   existing output is replaced only with ``overwrite``, and only one the tool wrote), its folders made first.
2. **Map**: :meth:`Import.map` runs the tool's frame function over the frames, spread over worker processes
   (:func:`depthseg.parallel.process_map`, results in input order), with a progress bar. A frame function never
   raises for bad input: it returns the frame's **record** (:class:`Record`: ``id``, ``outcome``, ``reason`` and the
   tool's own fields), a :class:`FrameError` giving the outcome and one-line reason of a frame it cannot import.
3. **Strict stop**: with ``strict`` the first record with a problem stops the import, naming the frame.
4. **Publish or discard**: :meth:`Import.publish` writes ``manifest.json`` (:class:`Manifest`) into the staging
   folder and renames it into place; an error or an interruption inside the ``with`` block removes the staging
   folder instead, so an import never leaves anything half-written.
5. **Summary**: :func:`outcome_lines` (the count of each outcome), :func:`replaced_line` and :func:`problem_lines`
   (each problem's one-line reason) for the tool's printed summary.

:func:`read_manifest` reads a dataset's manifest back (``add-gt`` does).
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path
from types import TracebackType
from typing import Any, Protocol, TypedDict, TypeVar

from tqdm import tqdm

from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_json
from depthseg.io.staging import StagedDir
from depthseg.parallel import process_map

#: the manifest's file name in a dataset (also the marker of a folder an importer may replace)
MANIFEST = "manifest.json"


class FrameError(Exception):
    """A frame that cannot be imported; ``outcome`` names the kind of problem (a key of the tool's outcomes) and
    ``reason`` says what is wrong in one line, naming the file."""

    def __init__(self, outcome: str, reason: str) -> None:
        super().__init__(reason)
        self.outcome = outcome
        self.reason = reason


class Record(Protocol):
    """What the skeleton reads of a frame's record (each tool's record dataclass has more)."""

    id: str
    outcome: str
    reason: str | None


R = TypeVar("R", bound=Record)
F = TypeVar("F")


class ManifestFrame(TypedDict, total=False):
    """One frame of ``manifest.json``: ``id`` and ``outcome`` always; ``reason`` (None when imported), ``raw`` (the
    KITTI raw ``date``, ``drive``, ``frame``), ``checks`` (``image_size`` ``[w, h]`` and the tool's checks), ``split``
    and the tool's own fields."""

    id: str
    outcome: str
    reason: str | None
    raw: dict[str, str] | None
    checks: dict[str, Any]
    split: str | None


class Manifest(TypedDict, total=False):
    """``manifest.json`` of a dataset an importer wrote.

    ``version``, ``created`` (UTC, ISO 8601), ``command`` (argv or None), ``options`` (the run's options),
    ``summary`` (the count of each outcome and of each split), ``splits`` (held-out drives and the like), ``frames``
    (one :class:`ManifestFrame` each); ``tool`` (import-dc, import-cityscapes); ``added`` (what ``add-gt`` added
    later). The tool's return value, not the file, also holds ``replaced`` (what ``--overwrite`` removed).
    """

    version: int
    tool: str
    created: str
    command: list[str] | None
    options: dict[str, Any]
    summary: dict[str, Any]
    splits: dict[str, Any]
    frames: list[ManifestFrame]
    added: list[dict[str, Any]]
    replaced: list[str]


class Import:
    """One import into a staged folder; use as a context manager around everything that writes into it.

    Args:
        staged: the tool's staging folder (its output, ``overwrite``, marker :data:`MANIFEST`, tool name).
        folders: sub-folders to make before any frame is written (``image_2``, ``depth/cityscapes``...).
    """

    def __init__(self, staged: StagedDir, folders: Iterable[str] = ()) -> None:
        self.staged, self.folders = staged, tuple(folders)
        self.path = staged.path

    def __enter__(self) -> Import:
        try:
            for folder in self.folders:
                (self.path / folder).mkdir(parents=True)
        except BaseException:
            self.staged.discard()
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is not None:
            self.staged.discard()

    def map(self, frame_fn: Callable[[F, Any, Path], R], frames: Sequence[F], context: Any, *,
            ok: Iterable[str], strict: bool = False, stop: Callable[[R], str] | None = None, workers: int = 1,
            chunksize: int = 1, desc: str | None = None, progress: bool | None = None) -> list[R]:
        """``frame_fn(frame, context, staging folder)`` for every frame; the records in input order.

        Args:
            ok: outcomes that are no problem (``strict`` stops at any other).
            stop: the strict stop's message for a record (default ``"<id>: <reason>"``).
            workers, chunksize: worker processes and frames a task (``frame_fn`` and ``context`` are pickled).
            desc: the progress bar's label (default the tool's name). progress: show the bar (None: on a terminal).

        Raises:
            DepthsegError: with ``strict``, the first record whose outcome is not in ``ok``.
        """
        ok = tuple(ok)
        n = len(frames)
        results = process_map(frame_fn, frames, [context] * n, [self.path] * n, workers=workers,
                              chunksize=chunksize)
        records = []
        try:
            bar = tqdm(results, total=n, desc=desc or self.staged.tool, unit="frame",
                       disable=None if progress is None else not progress)
            for record in bar:
                if strict and record.outcome not in ok:
                    raise DepthsegError(stop(record) if stop else f"{record.id}: {record.reason}")
                records.append(record)
        finally:
            results.close()  # an early stop cancels the frames not started and waits for the running ones
        return records

    def publish(self, manifest: Mapping[str, Any]) -> list[str]:
        """Write ``manifest.json`` and publish the folder; returns what ``--overwrite`` removed (see
        :meth:`depthseg.io.staging.StagedDir.publish`)."""
        atomic_write_json(self.path / MANIFEST, manifest)
        return self.staged.publish()


def created_now() -> str:
    """The manifest's ``created``: now, UTC, to the second."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def count_outcomes(records: Iterable[Record], outcomes: Iterable[str]) -> dict[str, int]:
    """How many records have each of ``outcomes`` (in that order, zeros included)."""
    counts = Counter(r.outcome for r in records)
    return {k: counts.get(k, 0) for k in outcomes}


def first_problem(records: Iterable[Record]) -> str:
    """`` (first problem: <reason>)`` of the first record with a reason, or ``""``: the end of a "nothing could be
    imported" error."""
    reason = next((r.reason for r in records if r.reason), None)
    return f" (first problem: {reason})" if reason else ""


def outcome_lines(summary: Mapping[str, int], titles: Mapping[str, str], width: int = 5) -> list[str]:
    """One summary line an outcome: its title and count (right-aligned in ``width``)."""
    return [f"  {title:<20} {summary[key]:>{width}}" for key, title in titles.items()]


def replaced_line(manifest: Mapping[str, Any]) -> list[str]:
    """The line saying what ``--overwrite`` removed with the earlier output (none when nothing was)."""
    if not manifest.get("replaced"):
        return []
    return [f"  --overwrite replaced the earlier output; gone with it: {', '.join(manifest['replaced'])}"]


def problem_lines(frames: Iterable[Mapping[str, Any]], ok: Iterable[str], titles: Mapping[str, str],
                  max_problems: int = 20) -> list[str]:
    """``problems:`` and a line for each frame whose outcome is not in ``ok``: its id, outcome and reason (the
    first ``max_problems``; the rest are counted)."""
    ok = tuple(ok)
    problems = [f for f in frames if f["outcome"] not in ok]
    if not problems:
        return []
    lines = ["problems:"]
    for f in problems[:max_problems]:
        lines.append(f"  {f['id']} [{titles[f['outcome']]}] {f['reason']}")
    if len(problems) > max_problems:
        lines.append(f"  ... and {len(problems) - max_problems} more in {MANIFEST}")
    return lines


def read_manifest(path: Path, what: str = "a match-raw or import-dc output") -> Manifest:
    """A dataset's ``manifest.json``.

    Raises:
        DepthsegError: missing, or not a JSON object with a list of frames.
    """
    if not path.is_file():
        raise DepthsegError(f"{path}: not found (is {path.parent} {what}?)")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DepthsegError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(manifest, dict) or not isinstance(manifest.get("frames"), list):
        raise DepthsegError(f"{path}: not a dataset manifest (no frames list)")
    return manifest
