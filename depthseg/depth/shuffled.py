"""``shuffle:FOLDER`` (``shuffle:folder=FOLDER``): another source's maps, each frame given the map of a frame from
another drive (a control).

A depth map that does not belong to its image keeps everything a depth input brings apart from its content:
the statistics of the depth (ranges, holes, the road's gradient), the extra encoder and the training it gets. An
RGB-D model trained and scored on such maps measures what capacity and depth-shaped noise are worth; the gap
between it and the same model on the true maps is what the depth's correspondence with the image is worth.

Spec::

    shuffle:scadc               the maps of depth/scadc/, shuffled across drives, into depth/shuffle-scadc/
    shuffle:scadc,seed=1        another draw (folder shuffle-scadc-seed-1)

The partner of a frame is drawn within its own split (``train``, ``val``, ``test``: no held-out frame's map
enters training, and no training map enters scoring) and always from another drive: the split's drives are
put in a seeded order, and the ``j``-th frame of a drive (sorted ids) takes the ``j``-th frame (modulo its
length) of the next drive in that order. Every map of a split is then used about once. A split with a single
drive cannot be shuffled across drives and is refused. The pairing depends on the dataset's splits and drives
only, so shards (``--shard``) and reruns agree; ``source.json`` records it.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from depthseg.data.layout import DatasetLayout
from depthseg.depth.frame import Frame
from depthseg.depth.source import DepthSource, Options, SourceSpec, check_folder_name
from depthseg.errors import DepthsegError
from depthseg.io.depth_png import read_depth_png

SPLITS = ("train", "val", "test")


def _drive_of(layout: DatasetLayout, frame_id: str) -> str:
    drive = layout.recorded_drive(frame_id)
    if drive is not None:
        return drive
    raise DepthsegError(f"{layout.calib(frame_id)}: no source drive for frame {frame_id!r}, so its map cannot be "
                        f"drawn from another drive")


def partner_frames(layout: DatasetLayout, seed: int = 0) -> dict[str, str]:
    """Frame id -> the id whose map it takes (the pairing of the module doc), over every split that exists.

    Raises:
        DepthsegError: a split with frames of one drive only, or a frame without a recorded drive.
    """
    partners: dict[str, str] = {}
    for split in SPLITS:
        if not layout.split_file(split).is_file():
            continue
        by_drive: dict[str, list[str]] = defaultdict(list)
        for fid in layout.read_split(split):
            by_drive[_drive_of(layout, fid)].append(fid)
        drives = sorted(by_drive)
        if len(drives) < 2:
            raise DepthsegError(f"{layout.split_file(split)}: split {split!r} holds frames of one drive only "
                                f"({drives[0]}); shuffle needs at least two to give each frame another drive's map")
        order = [drives[i] for i in np.random.default_rng(seed).permutation(len(drives))]
        for i, drive in enumerate(order):
            mine, theirs = sorted(by_drive[drive]), sorted(by_drive[order[(i + 1) % len(order)]])
            for j, fid in enumerate(mine):
                partners[fid] = theirs[j % len(theirs)]
    if not partners:
        raise DepthsegError(f"{layout.root / 'splits'}: no train, val or test split to shuffle")
    return partners


class ShuffledSource(DepthSource):
    """Another source's maps, each frame taking the map of a frame of another drive of its split.

    Args:
        folder: the source folder under ``depth/`` whose maps are shuffled (e.g. ``scadc``).
        seed: the draw of the drive order.
    """

    kind = "shuffle"
    main = "folder"

    def __init__(self, folder: str, seed: int = 0) -> None:
        self.folder = check_folder_name(folder, "shuffle: folder")
        self.seed = seed
        self.requires = (self.folder,)
        self.root: Path | None = None
        self.partners: dict[str, str] = {}

    @classmethod
    def from_spec(cls, spec: SourceSpec) -> ShuffledSource:
        opts = Options(spec)
        folder = opts.get("folder", "", str)
        seed = opts.get("seed", 0, int)
        opts.done()
        if not folder:
            raise DepthsegError(f"source {spec.text!r}: name the maps to shuffle, e.g. shuffle:scadc")
        return cls(folder, seed=seed)

    @property
    def name(self) -> str:
        return f"shuffle-{self.folder}" + (f"-seed-{self.seed}" if self.seed else "")

    def bind(self, layout: DatasetLayout) -> None:
        self.root = Path(layout.root)
        self.partners = partner_frames(layout, self.seed)

    def compute(self, frame: Frame) -> np.ndarray:
        if self.root is None:
            raise DepthsegError(f"source {self.name!r}: not bound to a dataset (call bind(layout) first)")
        partner = self.partners.get(frame.frame_id)
        if partner is None:
            raise DepthsegError(f"{self.root / 'splits'}: frame {frame.frame_id} is in no split, so it has no "
                                f"partner frame")
        path = DatasetLayout(self.root).depth(self.folder, partner)
        depth = read_depth_png(path)
        frame.check_map(path, depth)
        return depth

    def config(self) -> dict[str, Any]:
        return {"kind": self.kind, "folder": self.folder, "seed": self.seed}
