"""Add ground truth to an existing dataset without touching anything else in it (``depthseg add-gt``).

A dataset matched without ``--depth-annotated`` (or ``--dense-depth``) has no ground truth, and ``match-raw
--overwrite`` would replace the whole folder, ``depth/`` maps included. ``add-gt`` reads the dataset's manifest
(each frame's raw date, drive and frame), finds each frame's map in the given folder, checks it (16-bit, the
frame's size), and writes ``DATA/groundtruth/`` (or ``DATA/dense/``) through a stage beside it, renamed into place
at the end. An existing ground-truth folder is refused unless ``--overwrite``, which replaces that folder only.
The manifest records what was added (per frame and in ``added``), written atomically after the folder.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from depthseg.data.importer import FrameError, Manifest, created_now, read_manifest
from depthseg.data.layout import DatasetLayout
from depthseg.data.match_raw import GROUND_TRUTH, check_optional_depth
from depthseg.errors import DepthsegError, KittiFormatError
from depthseg.io.atomic import atomic_write_json
from depthseg.io.mapping import RawFrameRef
from depthseg.io.staging import StagedDir

# Manifest outcomes of frames that are in a dataset (match-raw writes "matched", import-dc "imported").
IN_DATASET = ("matched", "imported")


@dataclass(frozen=True)
class AddResult:
    """What :func:`add_ground_truth` did for one kind."""

    kind: str
    folder: Path
    written: list[str]
    without: list[str]
    problems: dict[str, str]
    replaced: bool


def _frames(manifest: Manifest, path: Path) -> list[tuple[str, RawFrameRef, tuple[int, int]]]:
    out = []
    for f in manifest["frames"]:
        if f.get("outcome") not in IN_DATASET:
            continue
        try:
            raw, size = f["raw"], f["checks"]["image_size"]
            out.append((f["id"], RawFrameRef(raw["date"], raw["drive"], raw["frame"]), (int(size[0]), int(size[1]))))
        except (KeyError, TypeError, ValueError, IndexError):
            raise DepthsegError(f"{path}: frame {f.get('id')!r} lacks its raw date/drive/frame or image size") from None
    if not out:
        raise DepthsegError(f"{path}: no frame of the dataset is listed")
    return out


def add_ground_truth(data: str | Path, kind: str, source: str | Path, *, overwrite: bool = False,
                     strict: bool = False) -> AddResult:
    """Write ``DATA/<kind>/<id>.png`` from ``source`` for every frame of the dataset that has one there.

    Args:
        data: the dataset (a match-raw output).
        kind: ``"groundtruth"`` (``source`` = KITTI Depth Completion's ``data_depth_annotated``) or ``"dense"``
            (``source`` = the synthetic world's ``dense_depth``).
        source: the folder to take the maps from.
        overwrite: replace an existing ``DATA/<kind>/`` (nothing else is touched).
        strict: stop at the first map that is unusable (8-bit, another size) instead of listing it.

    Raises:
        DepthsegError: not a dataset, ``source`` missing, ``DATA/<kind>`` non-empty without ``overwrite``, no frame
            has a map there, or (``strict``) a bad map.
    """
    if kind not in GROUND_TRUTH:
        raise DepthsegError(f"unknown ground truth {kind!r}; valid: {', '.join(GROUND_TRUTH)}")
    flag, find = GROUND_TRUTH[kind]
    layout = DatasetLayout(data)
    manifest = read_manifest(layout.manifest)
    frames = _frames(manifest, layout.manifest)
    source = Path(source)
    if not source.is_dir():
        raise DepthsegError(f"{source}: {flag} folder not found")
    staged = StagedDir(layout.root / kind, overwrite, marker=None, tool="add-gt")
    written, without, problems, checks = [], [], {}, {}
    try:
        for fid, ref, size in frames:
            checks[fid] = {}
            try:
                path = check_optional_depth(find(source, ref), kind, size, checks[fid])
            except (FrameError, KittiFormatError) as e:
                problems[fid] = str(e)
                checks[fid] = {kind: False}
                if strict:
                    raise DepthsegError(f"{fid}: {e}") from None
                continue
            if path is None:
                without.append(fid)
                continue
            shutil.copyfile(path, staged.path / f"{fid}.png")
            written.append(fid)
        if not written:
            first = f" (first problem: {next(iter(problems.values()))})" if problems else ""
            raise DepthsegError(f"{source}: none of the dataset's {len(frames)} frames has a {kind} map there{first}")
        replaced = (layout.root / kind).is_dir() and any((layout.root / kind).iterdir())
        staged.publish()
    except BaseException:
        staged.discard()
        raise
    for f in manifest["frames"]:
        if f["id"] in checks:
            f["checks"] = {k: v for k, v in f["checks"].items() if k != kind and k != f"{kind}_pixels"}
            f["checks"].update(checks[f["id"]])
    opt = {"groundtruth": "depth_annotated", "dense": "dense_depth"}[kind]
    manifest.setdefault("options", {})[opt] = str(source)
    manifest.setdefault("added", []).append({
        "kind": kind, "from": str(source), "created": created_now(),
        "written": len(written), "without": len(without), "problems": problems, "replaced": replaced})
    atomic_write_json(layout.manifest, manifest)
    return AddResult(kind, layout.root / kind, written, without, problems, replaced)


def format_result(r: AddResult) -> str:
    lines = [f"add-gt {r.kind}: {len(r.written)} maps written to {r.folder}"
             + (" (replacing the earlier ones)" if r.replaced else "")
             + f", {len(r.without)} frames without one, {len(r.problems)} unusable"]
    for fid, reason in list(r.problems.items())[:20]:
        lines.append(f"  {fid}: {reason}")
    if len(r.problems) > 20:
        lines.append(f"  ... and {len(r.problems) - 20} more in manifest.json")
    return "\n".join(lines)
