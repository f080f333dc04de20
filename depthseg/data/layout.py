"""The canonical RGB-D dataset layout that ``match-raw`` writes and every later stage reads.

::

    OUT/image_2/<id>.png            left colour image (uint8 RGB)
    OUT/image_3/<id>.png            right colour image
    OUT/velodyne_raw/<id>.png       projected lidar of the left camera (KITTI depth PNG, metres * 256)
    OUT/velodyne_raw_right/<id>.png projected lidar of the right camera (``--right-lidar``)
    OUT/semantic/<id>.png           train ids (uint8, 0..18, 255 = ignore)
    OUT/groundtruth/<id>.png        KITTI Depth Completion ground truth (``--depth-annotated``), when it exists
    OUT/dense/<id>.png              full-frame ground-truth depth (``--dense-depth``; the synthetic world has it)
    OUT/calib/<id>.json             K, P2, P3, baseline, image size, source date/drive/frame (:meth:`read_calib`)
    OUT/depth/<source>/<id>.png     depth maps of a depth source (``depthseg depth``)
    OUT/splits/{train,val}.txt      frame ids, one a line
    OUT/splits/test.txt             frame ids of the test split (``match-raw --ratio TRAIN:VAL:TEST``), when asked
    OUT/splits/val_drives.txt       the held-out drives (val and test), one a line (keep them out of depth training)
    OUT/splits/test_drives.txt      the drives of the test frames, one a line, when there is a test split
    OUT/splits/fold_<k>/{train,val,val_drives}.txt  drive-grouped k-fold splits (``--folds K``): of the train
                                    drives when there is a test split, else of the train and val drives; read
                                    as the splits ``fold_<k>/train`` and ``fold_<k>/val``
    OUT/manifest.json               every frame with its provenance, checks and outcome

``<id>`` is the KITTI Semantics name, e.g. ``000002_10`` (``match-raw``), or ``<drive>_<frame>``, e.g.
``2011_09_26_drive_0001_sync_0000000005`` (``import-dc``, which writes no ``semantic/``). ``add-gt`` adds
``groundtruth/`` or ``dense/`` to an existing dataset.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

from depthseg.data.calib import FrameCalib
from depthseg.errors import DepthsegError

SPLITS = ("train", "val", "test")  # test is optional: only match-raw --ratio TRAIN:VAL:TEST writes it
FOLD_SPLIT = re.compile(r"fold_\d+/(train|val)")  # the splits of match-raw --folds K


def check_split_name(name: str, flag: str = "--split") -> str:
    """``name`` if it names a split a dataset can have: ``train``, ``val``, ``test`` or ``fold_<k>/train``,
    ``fold_<k>/val`` (``--folds``).

    Raises:
        DepthsegError: any other name.
    """
    if name in SPLITS or FOLD_SPLIT.fullmatch(name):
        return name
    raise DepthsegError(f"{flag} {name!r}: expected {', '.join(SPLITS)}, fold_<k>/train or fold_<k>/val")

# The optional ground truth folders and the flag that fills each (match-raw, import-dc and add-gt take the same).
GROUND_TRUTH_FLAGS = {"groundtruth": ("--depth-annotated", "data_depth_annotated"),
                      "dense": ("--dense-depth", "dense_depth")}


def ground_truth_hint(layout: DatasetLayout, kind: str) -> str:
    """How to add ground truth of ``kind`` to ``layout``'s dataset, for an error message."""
    flag, folder = GROUND_TRUTH_FLAGS.get(kind, ("--depth-annotated", "data_depth_annotated"))
    where = "" if (layout.root / kind).is_dir() else f"{layout.root / kind} does not exist; "
    return (f"{where}add it without losing depth/ with `depthseg add-gt --data {layout.root} {flag} <{folder}>`, "
            f"or match with {flag}")


def _read_lines(path: Path) -> list[str]:
    """The non-blank lines of a split or drive list, stripped."""
    return [ln.strip() for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip()]


@dataclass(frozen=True)
class DatasetLayout:
    """Paths inside one dataset folder."""

    root: Path

    def __init__(self, root: str | Path) -> None:
        object.__setattr__(self, "root", Path(root))

    def image_2(self, frame_id: str) -> Path:
        return self.root / "image_2" / f"{frame_id}.png"

    def image_3(self, frame_id: str) -> Path:
        return self.root / "image_3" / f"{frame_id}.png"

    def velodyne_raw(self, frame_id: str, right: bool = False) -> Path:
        return self.root / ("velodyne_raw_right" if right else "velodyne_raw") / f"{frame_id}.png"

    def semantic(self, frame_id: str) -> Path:
        return self.root / "semantic" / f"{frame_id}.png"

    def groundtruth(self, frame_id: str) -> Path:
        return self.root / "groundtruth" / f"{frame_id}.png"

    def dense(self, frame_id: str) -> Path:
        return self.root / "dense" / f"{frame_id}.png"

    def calib(self, frame_id: str) -> Path:
        return self.root / "calib" / f"{frame_id}.json"

    def depth(self, source: str, frame_id: str) -> Path:
        return self.root / "depth" / source / f"{frame_id}.png"

    def split_file(self, split: str) -> Path:
        return self.root / "splits" / f"{split}.txt"

    def fold_split_file(self, fold: int, split: str) -> Path:
        """``splits/fold_<k>/<split>.txt`` of ``--folds`` (``split``: train, val or val_drives)."""
        return self.root / "splits" / f"fold_{fold}" / f"{split}.txt"

    @property
    def val_drives_file(self) -> Path:
        return self.root / "splits" / "val_drives.txt"

    def read_val_drives(self) -> list[str]:
        """The held-out drives, val and test (``splits/val_drives.txt``): a depth network whose output feeds an
        evaluation on this dataset must not train on them.

        Raises:
            DepthsegError: the file is missing (a dataset written before the file existed: rerun its tool).
        """
        path = self.val_drives_file
        if not path.is_file():
            raise DepthsegError(f"{path}: validation drive list not found (written by match-raw and import-dc; "
                                f"rerun the tool that wrote {self.root})")
        return _read_lines(path)

    @property
    def test_drives_file(self) -> Path:
        return self.root / "splits" / "test_drives.txt"

    def read_test_drives(self) -> list[str]:
        """The drives of the test split (``splits/test_drives.txt``); also listed in ``splits/val_drives.txt``.

        Raises:
            DepthsegError: the file is missing (the dataset has no test split).
        """
        path = self.test_drives_file
        if not path.is_file():
            raise DepthsegError(f"{path}: test drive list not found ({self.root} has no test split; match-raw "
                                f"--ratio TRAIN:VAL:TEST writes one)")
        return _read_lines(path)

    @property
    def manifest(self) -> Path:
        return self.root / "manifest.json"

    def read_split(self, split: str) -> list[str]:
        """Frame ids of a split.

        Raises:
            DepthsegError: the split file is missing or lists no frame.
        """
        path = self.split_file(split)
        if not path.is_file():
            if split == "test":
                hint = "match-raw --ratio TRAIN:VAL:TEST writes one"
            elif FOLD_SPLIT.fullmatch(split):
                hint = "match-raw --folds K writes fold_0 .. fold_<K-1>"
            else:
                hint = f"is {self.root} a match-raw output?"
            raise DepthsegError(f"{path}: split file not found ({hint})")
        ids = _read_lines(path)
        if not ids:
            raise DepthsegError(f"{path}: split {split!r} is empty")
        return ids

    def read_calib(self, frame_id: str) -> FrameCalib:
        """The frame's calibration record (K, baseline, image size, projections, source).

        Raises:
            DepthsegError: the file is missing, not JSON, or lacks (or garbles) K, baseline or image_size.
        """
        path = self.calib(frame_id)
        try:
            record = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise DepthsegError(f"{path}: calibration not found") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise DepthsegError(f"{path}: not valid JSON ({e})") from None
        return FrameCalib.from_dict(record, path)

    def recorded_drive(self, frame_id: str) -> str | None:
        """The KITTI raw drive the frame comes from, as its calibration record's ``source.drive`` (match-raw and
        import-dc write it); None when the frame has no calibration record or the record names no drive.

        Raises:
            DepthsegError: a calibration record that cannot be read (see :meth:`read_calib`).
        """
        if not self.calib(frame_id).is_file():
            return None
        source = self.read_calib(frame_id).source
        return str(source.drive) if source is not None and source.drive else None
