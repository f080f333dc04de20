"""The synthetic world: drives of frames rendered, scanned and written in KITTI's layout.

Each drive is its own street (:func:`depthseg.synth.scene.make_scene`) driven at 10 Hz. Every frame writes
the stereo pair and the Velodyne scan; frames 5 .. n-6 of a drive (as in KITTI Depth Completion) also get
the projected scan and the accumulated ground truth (``lidar_gt="every"``: every frame does, from the scans of the
window clipped at the drive's ends); about one frame in ``semantics_every`` becomes a KITTI
Semantics frame. About 29 % of the mapping lines are empty, as in the real devkit: their semantics frames come
from a drive that is not published in ``raw/``. The summary counts each class's pixels in the semantics frames
of the published drives, over the whole image and the upper scene.

Everything follows from the seed: the same options give the same bytes, whatever the number of worker
processes.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from depthseg.errors import DepthsegError
from depthseg.io.atomic import atomic_write_json
from depthseg.io.labels import LABELS
from depthseg.io.staging import StagedDir
from depthseg.synth.lidar import Lidar, LidarSpec, accumulated_groundtruth, homogeneous_pixels, sparse_depth
from depthseg.synth.render import CameraRenderer
from depthseg.synth.rig import KITTI_SIZE, SensorRig, make_rig
from depthseg.synth.scene import Scene, make_scene
from depthseg.synth.writer import (
    WorldLayout,
    write_calibration,
    write_depth_png,
    write_mapping,
    write_oxts,
    write_rgb,
    write_semantics,
    write_timestamps,
    write_velodyne_bin,
)

FRAME_PERIOD = 0.1  # seconds (10 Hz)
ACCUMULATE = 5  # neighbouring scans each side for the ground truth (11 in all, as KITTI)
EMPTY_FRACTION = 58 / 200  # share of empty lines in the real train_mapping.txt
LABEL_NAMES = {lab.id: lab.name for lab in LABELS}
LIDAR_GT = ("kitti", "every")  # which frames get data_depth_velodyne and data_depth_annotated maps


@dataclass(frozen=True)
class SynthOptions:
    """Options of one ``depthseg synth`` run.

    Attributes:
        out: output folder (must be new or empty unless ``overwrite``).
        drives: number of published drives.
        frames_per_drive: frames of each drive (10 Hz).
        seed: the world's seed.
        size: ``(width, height)`` of the images, pixels.
        date: recording date folder name.
        semantics_every: about one frame in this many becomes a semantics frame (1 = every frame that has a
            next frame, as KITTI's "_11" image needs).
        overwrite: replace a non-empty ``out`` (only once the new world is complete).
        lidar: the scanner.
        workers: processes rendering drives in parallel (the world is the same for any number).
        lidar_gt: which frames get the projected scan and the accumulated ground truth: ``"kitti"`` frames
            5 .. n-6 of a drive, as KITTI Depth Completion (each from 11 scans); ``"every"`` every frame, from
            the scans of frames ``max(0, k-5) .. min(n-1, k+5)`` (sparser at a drive's ends).
    """

    out: Path
    drives: int = 3
    frames_per_drive: int = 20
    seed: int = 0
    size: tuple[int, int] = KITTI_SIZE
    date: str = "2011_09_26"
    semantics_every: int = 4
    overwrite: bool = False
    lidar: LidarSpec = field(default_factory=LidarSpec)
    workers: int = 1
    lidar_gt: str = "kitti"


def lidar_gt_frames(n: int, lidar_gt: str) -> range:
    """Frame numbers of an ``n``-frame drive that get the projected scan and the ground truth."""
    return range(n) if lidar_gt == "every" else range(ACCUMULATE, n - ACCUMULATE)


def accumulation_window(k: int, n: int) -> range:
    """Frames whose scans make frame ``k``'s ground truth: ``k-5 .. k+5``, clipped to the drive's ``n`` frames."""
    return range(max(0, k - ACCUMULATE), min(n - 1, k + ACCUMULATE) + 1)


def drive_rng(seed: int, drive: int, *stream: int) -> np.random.Generator:
    """The random generator of one drive (and optionally a sub-stream such as a frame's lidar noise)."""
    return np.random.default_rng([seed, drive, *stream])


class World:
    """Renders drives of one seed; the heavy per-camera state is built once.

    Args:
        opts: the options.
    """

    def __init__(self, opts: SynthOptions) -> None:
        self.opts = opts
        self.rig: SensorRig = make_rig(opts.size)
        self.cameras = {2: CameraRenderer(self.rig, 2), 3: CameraRenderer(self.rig, 3)}
        self.lidar = Lidar(opts.lidar, self.rig.velo_height)

    def scene(self, drive: int) -> Scene:
        """The street of drive ``drive`` (1-based number)."""
        duration = (self.opts.frames_per_drive + 1) * FRAME_PERIOD
        return make_scene(drive_rng(self.opts.seed, drive, 0), duration)

    def scans(self, scene: Scene, drive: int) -> list[np.ndarray]:
        """``[N, 4] float32`` Velodyne scans of every frame of a drive."""
        return [self.lidar.scan(scene, k * FRAME_PERIOD, drive_rng(self.opts.seed, drive, 1, k))
                for k in range(self.opts.frames_per_drive)]


class ClassShares:
    """Per-class pixel counts of semantics frames, over the whole image and its upper scene (above each column's
    top lidar return, :func:`depthseg.geometry.regions.upper_scene_mask`)."""

    def __init__(self) -> None:
        self.frames = 0
        self.counts = {"all": np.zeros(256, np.int64), "upper": np.zeros(256, np.int64)}

    def add(self, label: np.ndarray, upper: np.ndarray) -> None:
        """Count one frame: ``[H, W] uint8`` label ids and its ``[H, W] bool`` upper-scene mask."""
        self.frames += 1
        self.counts["all"] += np.bincount(label.ravel(), minlength=256)
        self.counts["upper"] += np.bincount(label[upper], minlength=256)

    def merge(self, other: ClassShares) -> None:
        self.frames += other.frames
        for region, counts in other.counts.items():
            self.counts[region] += counts

    def summary(self) -> dict[str, Any]:
        """``{"frames": n, "all": {class name: share}, "upper": {...}}``, shares of the region's pixels (0..1),
        classes in label-id order, absent classes left out."""
        out: dict[str, Any] = {"frames": self.frames}
        for region, counts in self.counts.items():
            total = max(int(counts.sum()), 1)
            out[region] = {LABEL_NAMES[i]: round(int(counts[i]) / total, 5) for i in np.flatnonzero(counts)}
        return out


def _plan_semantics(opts: SynthOptions) -> list[tuple[int, int] | None]:
    """Mapping lines: ``(drive, frame)`` of published frames, None for frames of the unpublished drive."""
    rng = drive_rng(opts.seed, 0, 2)
    n = opts.frames_per_drive
    refs: list[tuple[int, int] | None] = []
    for drive in range(1, opts.drives + 1):
        eligible = np.arange(0, max(n - 1, 1))  # the next raw frame (the "_11" image) must exist
        count = max(1, len(eligible) // opts.semantics_every)
        refs += [(drive, int(k)) for k in np.sort(rng.choice(eligible, size=count, replace=False))]
    refs += [None] * int(round(len(refs) * EMPTY_FRACTION / (1 - EMPTY_FRACTION)))
    order = rng.permutation(len(refs))
    return [refs[i] for i in order]


def write_drive(world: World, layout: WorldLayout, drive: int, split: str,
                semantics: dict[tuple[int, int], int], shares: ClassShares, progress=None) -> dict[str, Any]:
    """Render and write one published drive; returns its summary (frames, classes, lidar figures) and adds its
    semantics frames' labels to ``shares``."""
    opts, rig, calib = world.opts, world.rig, world.rig.calib
    scene = world.scene(drive)
    scans = world.scans(scene, drive)
    n = opts.frames_per_drive
    times = np.arange(n) * FRAME_PERIOD
    start = datetime.strptime(opts.date, "%Y_%m_%d") + timedelta(hours=13, minutes=10 * drive)
    write_timestamps(layout, drive, start, times + 0.05, FRAME_PERIOD)
    imu_in_velo = np.asarray(rig.imu_to_velo["T"], dtype=np.float64)  # X_velo = R X_imu + T: the unit sits at T
    positions = np.array([scene.velo_position(t, rig.velo_height) + imu_in_velo for t in times])
    write_oxts(layout, drive, start, times + 0.05, positions, scene.ego_speed)
    classes: set[int] = set()
    lidar_pixels = []
    pixels = {cam: [homogeneous_pixels(s, calib, cam) for s in scans] for cam in (2, 3)}
    gt_frames = lidar_gt_frames(n, opts.lidar_gt)
    for k in range(n):
        frames = {cam: r.render(scene, k * FRAME_PERIOD) for cam, r in world.cameras.items()}
        left_path = layout.raw_image(drive, 2, k)
        write_rgb(left_path, frames[2].rgb)
        write_rgb(layout.raw_image(drive, 3, k), frames[3].rgb)
        write_velodyne_bin(layout.raw_scan(drive, k), scans[k])
        write_depth_png(layout.dense_depth(drive, k), frames[2].depth)
        classes.update(np.unique(frames[2].label).tolist())
        if k in gt_frames:
            here = scene.velo_position(times[k], rig.velo_height)
            near = accumulation_window(k, n)
            offsets = [scene.velo_position(times[j], rig.velo_height) - here for j in near]
            for cam in (2, 3):
                sparse = sparse_depth(scans[k], calib, cam)
                write_depth_png(layout.velodyne_raw(split, drive, cam, k), sparse)
                if cam == 2:
                    lidar_pixels.append(int((sparse > 0).sum()))
                gt = accumulated_groundtruth([pixels[cam][j] for j in near], offsets, calib, frames[cam].depth,
                                             cam)
                write_depth_png(layout.groundtruth(split, drive, cam, k), gt)
        if (drive, k) in semantics:
            write_semantics(layout, semantics[(drive, k)], left_path, frames[2].label, frames[2].instance)
            from depthseg.geometry.regions import upper_scene_mask  # imports torch: only where a world is written

            upper = upper_scene_mask(sparse_depth(scans[k], calib, 2))
            shares.add(frames[2].label, upper)
        if progress is not None:
            progress.update(1)
    return {"drive": layout.drive_name(drive), "frames": n, "depth_split": split,
            "ego_speed_mps": round(scene.ego_speed, 3), "label_ids": sorted(classes),
            "median_lidar_pixels": int(np.median(lidar_pixels)) if lidar_pixels else None}


_WORKER: dict[str, Any] = {}  # this process's World (and the unpublished drive's scene)


def _init_worker(opts: SynthOptions) -> None:
    _WORKER["world"] = World(opts)


def _job(kind: str, arg: Any, root: Path, semantics: dict[tuple[int, int], int], lines: int,
         progress=None) -> tuple[dict[str, Any] | None, ClassShares]:
    """One drive (``arg`` its number), or semantics frames of the unpublished drive (``arg`` a list of
    ``(frame number, mapping line)``); returns the drive's summary (None for the unpublished drive) and the
    class counts of its semantics frames."""
    world = _WORKER["world"]
    opts = world.opts
    layout = WorldLayout(root, opts.date)
    shares = ClassShares()
    if kind == "drive":
        split = "val" if opts.drives >= 2 and arg == opts.drives else "train"
        return write_drive(world, layout, arg, split, semantics, shares, progress), shares
    # frames of a drive that is not in raw/: the semantics frames behind the empty mapping lines
    if "hidden" not in _WORKER:  # one long street, built once a process
        _WORKER["hidden"] = make_scene(drive_rng(opts.seed, opts.drives + 1, 0), lines * 1.0 + 1.0)
    scene = _WORKER["hidden"]
    for j, i in arg:
        frame = world.cameras[2].render(scene, j * 1.0)
        path = layout.semantics("image_2", i)
        write_rgb(path, frame.rgb)
        write_semantics(layout, i, path, frame.label, frame.instance)
        if progress is not None:
            progress.update(1)
    return None, shares


def _run_jobs(world: World, jobs: list[tuple[str, Any]], root: Path, semantics: dict[tuple[int, int], int],
              lines: int, progress):
    """Results of the jobs in order, computed in ``world.opts.workers`` processes (in this one for 1). Each
    job's files and numbers depend only on the seed, so the world is the same for any number of workers."""
    workers = world.opts.workers
    if workers <= 1:
        _WORKER["world"] = world
        try:
            for kind, arg in jobs:
                yield _job(kind, arg, root, semantics, lines, progress)
        finally:
            _WORKER.clear()
        return
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_init_worker, initargs=(world.opts,))
    try:
        futures = [pool.submit(_job, kind, arg, root, semantics, lines) for kind, arg in jobs]
        for (kind, arg), future in zip(jobs, futures):
            result = future.result()
            progress.update(world.opts.frames_per_drive if kind == "drive" else len(arg))
            yield result
    finally:  # no worker may still write into the staging folder once it is published or discarded
        pool.shutdown(wait=True, cancel_futures=True)


def synthesize(opts: SynthOptions) -> dict[str, Any]:
    """Generate the whole world into ``opts.out`` (staged beside it, renamed into place at the end).

    Returns:
        the world's summary, also written to ``OUT/synth.json``.

    Raises:
        DepthsegError: bad options, or a non-empty ``out`` without ``overwrite``.
    """
    if opts.drives < 1 or opts.drives > 9998:
        raise DepthsegError(f"--drives must be 1..9998, got {opts.drives}")
    try:
        datetime.strptime(opts.date, "%Y_%m_%d")
    except ValueError:
        raise DepthsegError(f"--date {opts.date!r}: expected a recording date like 2011_09_26") from None
    if opts.frames_per_drive < 2:
        raise DepthsegError(f"--frames-per-drive must be at least 2, got {opts.frames_per_drive}")
    if opts.semantics_every < 1:
        raise DepthsegError(f"--semantics-every must be at least 1, got {opts.semantics_every}")
    if opts.workers < 1:
        raise DepthsegError(f"--workers must be at least 1, got {opts.workers}")
    if opts.lidar_gt not in LIDAR_GT:
        raise DepthsegError(f"--lidar-gt {opts.lidar_gt!r}: expected {' or '.join(LIDAR_GT)}")
    try:
        world = World(opts)
    except ValueError as e:
        raise DepthsegError(str(e)) from None
    staged = StagedDir(opts.out, opts.overwrite, marker="synth.json", tool="synth")
    try:
        layout = WorldLayout(staged.path, opts.date)
        write_calibration(layout, world.rig)
        lines = _plan_semantics(opts)
        semantics = {ref: i for i, ref in enumerate(lines) if ref is not None}
        hidden = [(j, i) for j, i in enumerate(i for i, ref in enumerate(lines) if ref is None)]
        jobs: list[tuple[str, Any]] = [("drive", d) for d in range(1, opts.drives + 1)]
        step = max(opts.frames_per_drive, 1)
        jobs += [("hidden", hidden[k:k + step]) for k in range(0, len(hidden), step)]
        drives = []
        shares = ClassShares()
        total = opts.drives * opts.frames_per_drive + len(hidden)
        with tqdm(total=total, desc="synth", unit="frame", disable=None) as progress:
            for summary, counts in _run_jobs(world, jobs, staged.path, semantics, len(lines), progress):
                if summary is not None:
                    drives.append(summary)
                shares.merge(counts)
        write_mapping(layout, lines)
        summary = {
            "generator": "depthseg synth",
            "seed": opts.seed, "size": list(opts.size), "date": opts.date,
            "frames_per_drive": opts.frames_per_drive, "frame_period_s": FRAME_PERIOD,
            "camera_height_m": round(world.rig.camera_height(2), 4), "velodyne_height_m": world.rig.velo_height,
            "baseline_m": round(world.rig.calib.baseline, 6),
            "lidar": {"beams": 64, "elevations_deg": [round(float(e), 6) for e in opts.lidar.elevations_deg],
                      "azimuth_step_deg": float(np.diff(opts.lidar.azimuths_deg[:2])[0]),
                      "azimuth_half_deg": opts.lidar.azimuth_half_deg, "max_range_m": opts.lidar.max_range,
                      "range_noise_m": opts.lidar.range_noise},
            "semantics_every": opts.semantics_every, "lidar_gt": opts.lidar_gt,
            "mapping_lines": len(lines), "empty_mapping_lines": sum(ref is None for ref in lines),
            "class_shares": shares.summary(),
            "drives": drives,
        }
        if hasattr(os, "sync"):
            os.sync()  # the staged files are written without fsync (see depthseg.synth.writer): flush them once
        atomic_write_json(layout.root / "synth.json", summary)
        staged.publish()
    except BaseException:
        staged.discard()
        raise
    return summary


def summary_text(summary: dict[str, Any], out: Path) -> str:
    """Human-readable lines about a generated world."""
    lines = [f"synth: {len(summary['drives'])} drives x {summary['frames_per_drive']} frames "
             f"({summary['size'][0]}x{summary['size'][1]}, seed {summary['seed']}) -> {out}",
             f"  semantics frames {summary['mapping_lines']} ({summary['empty_mapping_lines']} empty mapping lines)"]
    shares = summary["class_shares"]
    if shares["frames"]:
        upper = shares["upper"]
        lines.append(f"  class pixel shares over the {shares['frames']} semantics frames of published drives, whole "
                     f"image (upper scene, above the top lidar return):")
        lines += [f"    {name:<14} {share * 100:5.1f} % ({upper.get(name, 0.0) * 100:5.1f} %)"
                  for name, share in sorted(shares["all"].items(), key=lambda kv: -kv[1])]
    for d in summary["drives"]:
        lines.append(f"  {d['drive']}: {len(d['label_ids'])} classes, depth split {d['depth_split']}, "
                     f"median lidar pixels {d['median_lidar_pixels'] or 'n/a (no depth-completion frames)'}")
    if summary["frames_per_drive"] < 2 * ACCUMULATE + 1 and summary.get("lidar_gt", "kitti") == "kitti":
        lines.append(f"  note: no KITTI Depth Completion folders (data_depth_velodyne, data_depth_annotated): they "
                     f"hold frames {ACCUMULATE}..n-{ACCUMULATE + 1} of a drive, which needs --frames-per-drive >= "
                     f"{2 * ACCUMULATE + 1} (or --lidar-gt every)")
    return "\n".join(lines)


