"""Deterministic train/val (and optionally test) splits: by frame (the SCADC paper's plain random split) or by
drive, drive-grouped k-fold partitions, and the shards of ``depthseg depth --shard``.

Frames of one drive overlap heavily (consecutive frames of one car ride), so a random frame split leaks
near-duplicates of training frames into validation. Splitting by drive keeps every drive on one side; the
drives are assigned so that the validation share is as close to the asked ratio as their sizes allow.

A second leak no frame split can see: a lidar-completion network (SCADC, ...) trained on KITTI Depth Completion's
train drives has seen the drives most KITTI Semantics frames come from. :func:`split_preferring` puts KITTI Depth
Completion's validation drives (:data:`DC_VAL_DRIVES`) into validation first, and the dataset lists every held-out
drive (val and test) in ``splits/val_drives.txt`` so that the depth network's training data can exclude them.

A third split, ``test`` (``--ratio TRAIN:VAL:TEST``), is drawn first and from whole drives (:func:`pick_test_drives`;
a random frame split draws test frames first as well); validation is then chosen among the other drives with the
validation share of the whole dataset.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from depthseg.errors import DepthsegError

# KITTI Depth Completion's validation drives (the same 13 in the official split and in public training codes).
DC_VAL_DRIVES = (
    "2011_09_26_drive_0002_sync", "2011_09_26_drive_0005_sync", "2011_09_26_drive_0013_sync",
    "2011_09_26_drive_0020_sync", "2011_09_26_drive_0023_sync", "2011_09_26_drive_0036_sync",
    "2011_09_26_drive_0079_sync", "2011_09_26_drive_0095_sync", "2011_09_26_drive_0113_sync",
    "2011_09_28_drive_0037_sync", "2011_09_29_drive_0026_sync", "2011_09_30_drive_0016_sync",
    "2011_10_03_drive_0047_sync",
)
_DRIVE = re.compile(r"^\d{4}_\d{2}_\d{2}_drive_\d{4}(_sync)?$")


def drive_name(text: str, what: str = "drive") -> str:
    """``2011_09_26_drive_0005`` or ``2011_09_26_drive_0005_sync`` -> ``2011_09_26_drive_0005_sync``.

    Raises:
        DepthsegError: not a KITTI raw drive name.
    """
    name = text.strip()
    if not _DRIVE.match(name):
        raise DepthsegError(f"{what} {text!r}: expected a KITTI raw drive like 2011_09_26_drive_0005_sync")
    return name if name.endswith("_sync") else f"{name}_sync"


def parse_drive_list(text: str, flag: str = "--val-drives") -> list[str]:
    """Comma-separated drive names, or ``@FILE`` with one a line (``#`` comments allowed); sorted, each once.

    Raises:
        DepthsegError: an empty list, a missing file, or a name that is not a drive.
    """
    if text.startswith("@"):
        path = Path(text[1:])
        if not path.is_file():
            raise DepthsegError(f"{path}: {flag} file not found")
        items = [ln.split("#", 1)[0] for ln in path.read_text(encoding="utf-8").splitlines()]
    else:
        items = text.split(",")
    drives = sorted({drive_name(i, flag) for i in items if i.strip()})
    if not drives:
        raise DepthsegError(f"{flag} {text!r}: names no drive")
    return drives


def dc_val_drives(annotated: Path | None) -> list[str]:
    """KITTI Depth Completion's validation drives: the folders of ``<annotated>/val/`` when a
    ``data_depth_annotated`` folder is given, else the published list :data:`DC_VAL_DRIVES`.

    Raises:
        DepthsegError: ``annotated`` has no ``val`` folder, or one without drives.
    """
    if annotated is None:
        return list(DC_VAL_DRIVES)
    val = Path(annotated) / "val"
    if not val.is_dir():
        raise DepthsegError(f"{val}: KITTI Depth Completion val folder not found (is {annotated} "
                            f"data_depth_annotated?)")
    drives = sorted(p.name for p in val.iterdir() if p.is_dir() and _DRIVE.match(p.name))
    if not drives:
        raise DepthsegError(f"{val}: holds no <date>_drive_NNNN_sync folder")
    return drives


def parse_ratio(text: str) -> tuple[int, ...]:
    """``"6:1"`` -> ``(6, 1)`` (train : val); ``"6:1:2"`` -> ``(6, 1, 2)`` (train : val : test).

    Raises:
        DepthsegError: not two or three whole numbers, a train part that is not positive or a negative part.
    """
    parts = text.split(":")
    try:
        ratio = tuple(int(p) for p in parts)
    except ValueError:
        ratio = ()
    if len(ratio) not in (2, 3):
        raise DepthsegError(f"--ratio {text!r}: expected TRAIN:VAL or TRAIN:VAL:TEST with whole numbers, e.g. 6:1")
    if ratio[0] <= 0 or min(ratio[1:]) < 0:
        raise DepthsegError(f"--ratio {text!r}: train part must be positive and the other parts not negative")
    return ratio


def has_test(ratio: Sequence[int]) -> bool:
    """Whether ``ratio`` asks for a test split (a third part above 0)."""
    return len(ratio) > 2 and ratio[2] > 0


def _share(n: int, ratio: Sequence[int], part: int) -> int:
    """Frames of ``n`` that part ``part`` of ``ratio`` asks for (the share of the whole, rounded)."""
    return round(n * ratio[part] / sum(ratio)) if part < len(ratio) else 0


def _val_target(n: int, ratio: Sequence[int]) -> int:
    return _share(n, ratio, 1)


def split_by_frame(ids: Sequence[str], ratio: tuple[int, int], seed: int) -> tuple[list[str], list[str]]:
    """Random frame split; returns sorted ``(train, val)``. Both sides are non-empty when there are two
    frames or more and the ratio asks for validation."""
    train, val, _ = split_frames_with_test(ids, ratio[:2], seed)
    return train, val


def split_frames_with_test(ids: Sequence[str], ratio: Sequence[int], seed: int) -> tuple[list[str], list[str],
                                                                                          list[str]]:
    """Random three-way frame split (``--split-by frame --ratio TRAIN:VAL:TEST``): the first frames of one seeded
    permutation go to test, the next to val; for a two-part ratio this is :func:`split_by_frame`.

    Returns:
        sorted ``(train, val, test)`` frame ids; every split the ratio asks for is non-empty when there are
        frames enough (one a split).
    """
    ids = sorted(ids)
    n = len(ids)
    wanted = [part for part in (1, 2) if part < len(ratio) and ratio[part] > 0]
    counts = {part: _share(n, ratio, part) for part in (1, 2)}
    if n > len(wanted):  # room for one frame in each asked-for split and one in train
        for part in wanted:
            counts[part] = max(counts[part], 1)
        while counts[1] + counts[2] > n - 1:  # train keeps a frame: trim the larger held-out split
            counts[max(wanted, key=lambda p: (counts[p], p))] -= 1
    order = np.random.default_rng(seed).permutation(n)
    test = {ids[i] for i in order[:counts[2]]}
    val = {ids[i] for i in order[counts[2]:counts[2] + counts[1]]}
    return [i for i in ids if i not in val and i not in test], sorted(val), sorted(test)


def _closest_subset(drives: Sequence[str], sizes: Sequence[int], target: int, both_sides: bool,
                    nonempty: bool = False) -> set[str]:
    """Drives whose frame counts sum closest to ``target`` (0/1 subset sum; ties: the smaller sum, then the order
    of ``drives``). With ``both_sides`` a sum of 0 or of everything is avoided where another exists; with
    ``nonempty`` a sum of 0 is (where a drive has frames)."""
    n = sum(sizes)
    by_sum: dict[int, int] = {0: -1}  # by_sum[s] = index of the drive that first reached total s (-1 for s = 0)
    for i, size in enumerate(sizes):
        for s in sorted(by_sum, reverse=True):
            by_sum.setdefault(s + size, i)
    candidates = list(by_sum)
    if both_sides:
        candidates = [s for s in candidates if 0 < s < n] or candidates
    if nonempty:
        candidates = [s for s in candidates if s > 0] or candidates
    best = min(candidates, key=lambda s: (abs(s - target), s))
    chosen = set()
    s = best
    while s:
        i = by_sum[s]
        chosen.add(drives[i])
        s -= sizes[i]
    return chosen


def _seeded_order(drives: Sequence[str], seed: int) -> list[str]:
    drives = sorted(drives)
    return [drives[i] for i in np.random.default_rng(seed).permutation(len(drives))]


def _sides(groups: Mapping[str, Sequence[str]], val_drives: set[str]) -> tuple[list[str], list[str]]:
    train = sorted(f for d in groups if d not in val_drives for f in groups[d])
    val = sorted(f for d in groups if d in val_drives for f in groups[d])
    return train, val


def split_by_drive(
    groups: Mapping[str, Sequence[str]], ratio: Sequence[int], seed: int, total: int | None = None
) -> tuple[list[str], list[str]]:
    """Split whole drives; the validation frame count is the reachable one closest to the ratio.

    Args:
        groups: drive name -> its frame ids.
        ratio: ``(train, val)`` parts, or ``(train, val, test)`` when ``groups`` are what test left.
        seed: picks among equally good assignments.
        total: frames of the whole dataset the validation share is taken of (default: those of ``groups``).

    Returns:
        sorted ``(train, val)`` frame ids; no drive has frames in both.
    """
    order = _seeded_order(groups, seed)
    sizes = [len(groups[d]) for d in order]
    target = _val_target(sum(sizes) if total is None else total, ratio)
    return _sides(groups, _closest_subset(order, sizes, target, len(order) >= 2 and ratio[1] > 0))


def pick_test_drives(groups: Mapping[str, Sequence[str]], ratio: Sequence[int], seed: int,
                     exclude: Sequence[str] = (), keep: int = 1) -> list[str]:
    """The test drives of a three-part ratio, chosen before validation: whole drives (not in ``exclude``) whose
    frame count is the reachable one closest to the test share of all frames, at least one drive, and at least
    ``keep`` of the candidate drives left for the other splits.

    Args:
        groups: drive name -> its frame ids.
        ratio: ``(train, val, test)`` parts.
        seed: picks among equally good assignments (as :func:`split_by_drive`).
        exclude: drives that may not be test drives (``--val-drives``, ``--split-by dc``'s validation drives).
        keep: candidate drives the other splits need (train, and val when it must come from them).

    Returns:
        the sorted test drives.

    Raises:
        DepthsegError: fewer than ``keep + 1`` candidate drives have frames.
    """
    order = _seeded_order([d for d in groups if groups[d] and d not in exclude], seed)
    if len(order) < keep + 1:
        splits = "train, val and test" if keep > 1 else "train and test"
        raise DepthsegError(f"--ratio {':'.join(map(str, ratio))}: {splits} need at least {keep + 1} drives with "
                            f"matched frames{' besides the validation drives' if exclude else ''}, found "
                            f"{len(order)}")
    sizes = [len(groups[d]) for d in order]
    target = _share(sum(len(v) for v in groups.values()), ratio, 2)
    chosen = _closest_subset(order, sizes, target, both_sides=True, nonempty=True)
    if len(order) - len(chosen) < keep:  # too few drives left: the smallest ones are kept out of test
        spare = set(sorted(order, key=lambda d: len(groups[d]))[:keep])  # stable: the seed orders equal sizes
        rest = [d for d in order if d not in spare]
        chosen = _closest_subset(rest, [len(groups[d]) for d in rest], target, both_sides=False, nonempty=True)
    return sorted(chosen)


def split_with_val_drives(groups: Mapping[str, Sequence[str]], val_drives: Sequence[str]) -> tuple[list[str],
                                                                                                  list[str]]:
    """Exactly the named drives' frames in validation (``--val-drives``); sorted ``(train, val)``."""
    return _sides(groups, set(val_drives))


def split_preferring(
    groups: Mapping[str, Sequence[str]], preferred: Sequence[str], ratio: Sequence[int], seed: int,
    total: int | None = None,
) -> tuple[list[str], list[str]]:
    """Validation takes every ``preferred`` drive that has frames, then whole other drives until its share is the
    reachable one closest to the ratio (``--split-by dc``: KITTI Depth Completion's validation drives first).

    Args:
        total: frames of the whole dataset the validation share is taken of (default: those of ``groups``;
            given when test drives were taken out of ``groups`` first).

    Returns:
        sorted ``(train, val)`` frame ids; no drive has frames in both.
    """
    first = {d for d in preferred if groups.get(d)}
    n = sum(len(v) for v in groups.values()) if total is None else total
    target = _val_target(n, ratio)
    have = sum(len(groups[d]) for d in first)
    rest = _seeded_order([d for d in groups if d not in first], seed)
    if have < target and rest:
        sizes = [len(groups[d]) for d in rest]
        extra = _closest_subset(rest, sizes, target - have, both_sides=False)
        if len(extra) == len(rest) and len(rest) >= 2:  # never leave training without a drive
            extra = _closest_subset(rest, sizes, target - have, both_sides=True)
        first |= extra
    return _sides(groups, first)


def drive_folds(groups: Mapping[str, Sequence[str]], k: int, seed: int, what: str = "drive(s)") -> list[list[str]]:
    """``k`` drive-grouped folds of about equal frame counts (as scikit-learn's ``GroupKFold``: the largest drive
    first, each to the fold with the fewest frames so far; ``seed`` orders drives of equal size).

    Args:
        groups: drive name -> its frame ids (the frames the folds partition).
        k: how many folds.
        seed: orders drives of equal size.
        what: what the drives are, for the error message (``"training drive(s)"``).

    Returns:
        for each fold, its sorted drives; every drive is in exactly one fold.

    Raises:
        DepthsegError: ``k`` below 2, or more folds than drives.
    """
    if k < 2:
        raise DepthsegError(f"--folds {k}: needs at least 2 folds")
    if k > len(groups):
        raise DepthsegError(f"--folds {k}: only {len(groups)} {what} have frames, so at most {len(groups)} folds")
    order = sorted(_seeded_order(groups, seed), key=lambda d: -len(groups[d]))  # stable: seed breaks ties
    folds: list[list[str]] = [[] for _ in range(k)]
    counts = [0] * k
    for d in order:
        i = min(range(k), key=lambda j: (counts[j], j))
        folds[i].append(d)
        counts[i] += len(groups[d])
    return [sorted(f) for f in folds]


def parse_shard(text: str) -> tuple[int, int]:
    """``"2/8"`` -> ``(2, 8)``: shard K of N, 1 <= K <= N.

    Raises:
        DepthsegError: not K/N with whole numbers in range.
    """
    k, sep, n = text.partition("/")
    try:
        shard = (int(k), int(n))
    except ValueError:
        shard = None
    if not sep or shard is None or shard[1] < 1 or not 1 <= shard[0] <= shard[1]:
        raise DepthsegError(f"--shard {text!r}: expected K/N with 1 <= K <= N, e.g. 1/4")
    return shard


def shard_frames(ids: Sequence[str], k: int, n: int) -> list[str]:
    """Shard ``k`` of ``n`` (1-based) of the frames: every ``n``-th id of the sorted ids, starting at the ``k``-th.

    The ``n`` shards partition ``ids`` (each id in exactly one shard), their sizes differ by at most one, and the
    partition depends only on the set of ids, not on their order.
    """
    return sorted(set(ids))[k - 1::n]
