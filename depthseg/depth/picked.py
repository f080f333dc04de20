"""``pick:A,B,...`` (``pick:from=A,from=B,...``): one folder of maps assembled from several, each frame's map taken
from the first listed folder that holds one (cross-fitted depth).

Cross-fitting: a segmenter trained on SCADC depth of its training frames should get depth as good as that of the
frames it is scored on. A SCADC trained on those very frames gives them in-sample depth, better than the held-out
frames get, and the segmenter learns to trust depth more than it should. With a test split, ``match-raw --folds K``
partitions the training drives; fold k's SCADC trains on ``fold_<k>/train`` (every training drive but fold k's) and
writes the maps of ``fold_<k>/val``; the SCADC trained on all of ``train`` writes those of every frame; then::

    pick:scadc-fold0,scadc-fold1,scadc,name=scadc-xfit

takes each training frame's map from the model that did not train on its drive, and every val and test frame's
from the full model, into ``depth/scadc-xfit/``.

Spec: ``pick:A,B,...`` names folders under ``depth/`` (each bare value adds one to the list option ``from``), the
first that holds a frame's map giving it; ``name=FOLDER`` (or ``depthseg depth --name``), after the folders, names
the output folder, by default ``pick-A-B-...``. The source ``requires`` no
folder (that would demand every frame of every folder): :meth:`PickSource.bind` checks that the folders exist and
:meth:`PickSource.plan`, before the first map, that one of them holds each frame's map; a frame none holds is an
error naming the frame and the folders.

The maps are copied exactly (KITTI depth PNGs read and written again are the same values). Beside them
``picked.json`` records where each frame's map came from (:func:`read_picked`)::

    {"folders": ["scadc-fold0", "scadc-fold1", "scadc"], "counts": {"scadc-fold0": 12, ...},
     "frames": {"000000_10": "scadc-fold0", ...}}

When the chosen folder of every frame of a run has its confidence map (``depth/<folder>-confidence/<id>.png``,
written by the ``scadc`` source), those are copied to ``depth/<name>-confidence/`` too, so that
``evaluate-depth``'s confidence table covers the assembled folder; otherwise none is.
"""

from __future__ import annotations

import fcntl
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from depthseg.data.layout import DatasetLayout
from depthseg.depth.frame import Frame
from depthseg.depth.scadc_source import confidence_folder
from depthseg.depth.source import DepthSource, Options, SourceSpec, check_folder_name
from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_bytes, atomic_write_json
from depthseg.io.depth_png import read_depth_png

PICKED_RECORD = "picked.json"
_LOCK = ".picked.lock"  # serialises the record's read-modify-write between --shard runs


def read_picked(layout: DatasetLayout, name: str) -> dict[str, str]:
    """Frame id -> the folder its map in ``depth/<name>/`` was picked from, for the frames whose map is there.

    Raises:
        DepthsegError: ``depth/<name>/picked.json`` is missing or not a pick record.
    """
    path = layout.root / "depth" / name / PICKED_RECORD
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        frames = record["frames"]
    except FileNotFoundError:
        raise DepthsegError(f"{path}: not found (is depth/{name} written by the pick source?)") from None
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as e:
        raise DepthsegError(f"{path}: not a pick record ({e})") from None
    return {fid: str(folder) for fid, folder in frames.items() if layout.depth(name, fid).is_file()}


class PickSource(DepthSource):
    """Each frame's map from the first of ``folders`` that holds one.

    Args:
        folders: folders under ``depth/``, in order of preference.
        name: output folder; default ``pick-<folders joined by '-'>``.
    """

    kind = "pick"
    main = "from"

    def __init__(self, folders: Sequence[str], name: str | None = None) -> None:
        if not folders:
            raise DepthsegError("pick: name the folders to pick from, e.g. pick:scadc-fold0,scadc-fold1,scadc")
        self.folders = tuple(check_folder_name(f, "pick: folder") for f in folders)
        twice = [f for i, f in enumerate(self.folders) if f in self.folders[:i]]
        if twice:
            raise DepthsegError(f"pick: folder {twice[0]!r} listed twice")
        self._name = check_folder_name(name, "pick: name") if name else "pick-" + "-".join(self.folders)
        if self._name in self.folders:
            raise DepthsegError(f"pick: output folder {self._name!r} is one of the folders it picks from")
        self.root: Path | None = None
        self.confidence = False
        self._last: tuple[str, str] | None = None

    @classmethod
    def from_spec(cls, spec: SourceSpec) -> PickSource:
        opts = Options(spec)
        folders = opts.get_list("from")
        name = opts.get("name", "", str) or None
        opts.done()
        if not folders:
            raise DepthsegError(f"source {spec.text!r}: name the folders to pick from, e.g. "
                                f"pick:scadc-fold0,scadc-fold1,scadc")
        return cls(folders, name=name)

    @property
    def name(self) -> str:
        return self._name

    def config(self) -> dict[str, Any]:
        return {"kind": self.kind, "folders": list(self.folders)}

    def _layout(self) -> DatasetLayout:
        if self.root is None:
            raise DepthsegError(f"source {self.name!r}: not bound to a dataset (call bind(layout) first)")
        return DatasetLayout(self.root)

    def choose(self, frame_id: str) -> str | None:
        """The first folder that holds the frame's map, or None."""
        layout = self._layout()
        return next((f for f in self.folders if layout.depth(f, frame_id).is_file()), None)

    def bind(self, layout: DatasetLayout) -> None:
        """Check that every folder exists (a misspelt or unwritten one is an error, not a folder to skip)."""
        self.root = Path(layout.root)
        for folder in self.folders:
            path = self.root / "depth" / folder
            if not path.is_dir():
                raise DepthsegError(f"{path}: folder not found, needed by source {self.name!r} (write its maps "
                                    f"first with `depthseg depth --source ...`)")

    def plan(self, layout: DatasetLayout, frame_ids: Sequence[str]) -> None:
        """Pick each frame's folder, refuse a frame none holds, decide whether confidence maps are copied, and
        record the choices in ``picked.json`` (see the module doc)."""
        chosen = {fid: self.choose(fid) for fid in frame_ids}
        lacking = [fid for fid, folder in chosen.items() if folder is None]
        if lacking:
            raise DepthsegError(f"{layout.root / 'depth'}: frame {lacking[0]} has a map in none of "
                                f"{', '.join(self.folders)} (source {self.name!r}; {len(lacking)} of {len(chosen)} "
                                f"frames lack one)")
        depth = layout.root / "depth"
        self.confidence = bool(chosen) and all((depth / confidence_folder(folder) / f"{fid}.png").is_file()
                                               for fid, folder in chosen.items())
        self._record(layout, chosen)

    def _record(self, layout: DatasetLayout, chosen: dict[str, str]) -> None:
        folder = layout.root / "depth" / self.name
        path = folder / PICKED_RECORD
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(folder / _LOCK, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            try:
                old = json.loads(path.read_text(encoding="utf-8"))["frames"]
            except (OSError, ValueError, KeyError, TypeError):  # none yet, or unreadable: rebuilt from this run
                old = {}
            frames = {fid: f for fid, f in old.items() if f in self.folders and layout.depth(self.name, fid).is_file()}
            frames.update(chosen)
            frames = dict(sorted(frames.items()))
            counts = {f: sum(v == f for v in frames.values()) for f in self.folders}
            atomic_write_json(path, {"folders": list(self.folders), "counts": counts, "frames": frames})
        finally:
            os.close(fd)

    def compute(self, frame: Frame) -> np.ndarray:
        folder = self.choose(frame.frame_id)
        if folder is None:
            raise DepthsegError(f"{self.root / 'depth'}: frame {frame.frame_id} has a map in none of "
                                f"{', '.join(self.folders)} (source {self.name!r})")
        path = self._layout().depth(folder, frame.frame_id)
        depth = read_depth_png(path)
        frame.check_map(path, depth)
        self._last = (frame.frame_id, folder)
        return depth

    def write_extras(self, layout: DatasetLayout, frame_id: str) -> None:
        """Copy the picked folder's confidence map of the frame (when :meth:`plan` found one for every frame)."""
        if not self.confidence:
            return
        if self._last is None or self._last[0] != frame_id:
            raise DepthsegError(f"frame {frame_id}: source {self.name!r} has not picked its map yet")
        source = layout.root / "depth" / confidence_folder(self._last[1]) / f"{frame_id}.png"
        atomic_write_bytes(layout.root / "depth" / confidence_folder(self.name) / f"{frame_id}.png",
                           source.read_bytes())
