"""``external:DIR`` (``external:dir=DIR``): depth maps computed elsewhere (PSMNet, SSDC, any network), one PNG a
frame, e.g. ``external:psmnet_out,kind=disparity``.

Files are matched by frame id: ``DIR/<id>.png``, e.g. ``DIR/000002_10.png``. Two kinds:

* ``kind=depth`` (default): KITTI depth PNGs, uint16, metres = value / 256, 0 = unknown.
* ``kind=disparity``: KITTI disparity PNGs of the left camera, uint16, pixels = value / 256, 0 = invalid;
  turned into depth with each frame's calibration, ``depth = focal * baseline / disparity``.
* ``kind=auto``: disparity when the folder's name starts with ``disp`` (KITTI's ``disp_occ_0``, ``disp_noc_0``,
  PSMNet's ``disparity``), depth otherwise.

8-bit PNGs are refused (a map stored in 8 bits has lost its precision), as is a map whose size differs from
the frame's. The output folder is ``external-<dirname>`` unless ``name=...`` is given (letters, digits, ``.``,
``_`` and ``-`` only, not ``.`` or ``..``: a folder directly under ``OUT/depth/``). The folder DIR is checked when
the maps are written (:meth:`ExternalSource.bind`), not when the source is built, so that its output folder can be
named before DIR exists. A DIR holding ``,`` is given with ``--source-arg dir=DIR``.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from depthseg.depth.frame import Frame
from depthseg.depth.source import DepthSource, Options, SourceSpec, check_folder_name
from depthseg.errors import DepthsegError
from depthseg.geometry.disparity import disparity_to_depth
from depthseg.io.depth_png import read_depth_png, read_disparity_png

KINDS = ("depth", "disparity", "auto")


def resolve_kind(directory: Path, kind: str) -> str:
    """``depth`` or ``disparity``: ``kind`` itself, or for ``auto`` the folder-name rule of the module doc."""
    if kind != "auto":
        return kind
    return "disparity" if directory.name.lower().startswith("disp") else "depth"


class ExternalSource(DepthSource):
    """Per-frame maps from a folder.

    Args:
        directory: folder holding ``<id>.png``.
        kind: ``"depth"``, ``"disparity"`` or ``"auto"`` (see the module doc).
        name: output folder name; default ``external-<dirname>``.
    """

    kind = "external"
    main = "dir"

    def __init__(self, directory: str | Path, kind: str = "depth", name: str | None = None) -> None:
        self.directory = Path(directory)
        if kind not in KINDS:
            raise DepthsegError(f"external: kind must be one of {', '.join(KINDS)}, got {kind!r}")
        self.map_kind = resolve_kind(self.directory, kind)
        default = "external-" + re.sub(r"[^A-Za-z0-9._-]+", "_", self.directory.resolve().name)
        self._name = check_folder_name(name, "external: name") if name else default

    @classmethod
    def from_spec(cls, spec: SourceSpec) -> ExternalSource:
        opts = Options(spec)
        directory = opts.get("dir", "", str)
        kind = opts.get("kind", "depth", str, KINDS)
        name = opts.get("name", "", str) or None
        opts.done()
        if not directory:
            raise DepthsegError(f"source {spec.text!r}: give the folder, e.g. external:/maps/psmnet")
        return cls(directory, kind=kind, name=name)

    def bind(self, layout: Any) -> None:
        """Check that the folder exists."""
        if not self.directory.is_dir():
            raise DepthsegError(f"{self.directory}: external depth folder not found")

    @property
    def name(self) -> str:
        return self._name

    def path(self, frame_id: str) -> Path:
        """The file that holds a frame's map."""
        return self.directory / f"{frame_id}.png"

    def compute(self, frame: Frame) -> np.ndarray:
        path = self.path(frame.frame_id)
        if not path.is_file():
            raise DepthsegError(f"{path}: external {self.map_kind} map of frame {frame.frame_id} not found")
        if self.map_kind == "disparity":
            raw = read_disparity_png(path)
        else:
            raw = read_depth_png(path)
        frame.check_map(path, raw)
        if self.map_kind == "disparity":
            return disparity_to_depth(raw, frame.focal, frame.baseline)
        return raw

    def config(self) -> dict[str, Any]:
        return {"kind": self.kind, "directory": str(self.directory), "map_kind": self.map_kind}
