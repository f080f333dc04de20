"""Where and how the synthetic world is written: KITTI's own folder layout and file formats.

::

    DIR/raw/<date>/calib_{cam_to_cam,velo_to_cam,imu_to_velo}.txt
    DIR/raw/<date>/<date>_drive_<NNNN>_sync/image_0{2,3}/data/%010d.png (+ timestamps.txt)
    DIR/raw/<date>/<date>_drive_<NNNN>_sync/velodyne_points/data/%010d.bin (+ timestamps{,_start,_end}.txt)
    DIR/raw/<date>/<date>_drive_<NNNN>_sync/oxts/data/%010d.txt (+ dataformat.txt, timestamps.txt)
    DIR/data_semantics/training/{image_2,semantic,semantic_rgb,instance}/%06d_10.png
    DIR/devkit/mapping/train_mapping.txt
    DIR/data_depth_velodyne/{train,val}/<drive>/proj_depth/velodyne_raw/image_0{2,3}/%010d.png
    DIR/data_depth_annotated/{train,val}/<drive>/proj_depth/groundtruth/image_0{2,3}/%010d.png
    DIR/dense_depth/<drive>/image_02/%010d.png     (not in KITTI: full-frame ground-truth depth, 0 = sky)
    DIR/synth.json                                 (not in KITTI: how the world was made)
"""

from __future__ import annotations

from datetime import datetime, timedelta
from pathlib import Path

import cv2
import numpy as np

from depthseg.errors import DepthsegError
from depthseg.io.calibration import CAM_TO_CAM, VELO_TO_CAM
from depthseg.io.depth_png import encode_depth
from depthseg.io.labels import colorize_label_ids
from depthseg.synth.rig import SensorRig, format_calib

IMU_TO_VELO = "calib_imu_to_velo.txt"


# The world is written into a staging folder that is renamed into place only when complete
# (:class:`depthseg.io.staging.StagedDir`), so its files need no atomic rename of their own, nor a per-file
# fsync (which took half the time of a small world): :func:`depthseg.synth.world.synthesize` flushes them once,
# before it writes the marker ``synth.json``.
def write_bytes(path: Path, data: bytes) -> Path:
    """Write a file of the staged world, creating its folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


def write_text(path: Path, text: str) -> Path:
    return write_bytes(path, text.encode())


def write_png(path: Path, image: np.ndarray) -> Path:
    """Encode ``image`` (uint8 or uint16, BGR order) as PNG."""
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise DepthsegError(f"{path}: OpenCV could not encode a {image.dtype} array of shape {image.shape} as PNG")
    return write_bytes(path, buf.tobytes())


def write_depth_png(path: Path, depth: np.ndarray) -> Path:
    """``[H, W]`` metres as a KITTI depth PNG."""
    return write_png(path, encode_depth(depth))


def write_velodyne_bin(path: Path, points: np.ndarray) -> Path:
    """``[N, 4] float32`` points as a KITTI ``.bin``."""
    return write_bytes(path, np.asarray(points).astype("<f4").tobytes())


class WorldLayout:
    """Paths of one synthetic world rooted at ``root``."""

    def __init__(self, root: str | Path, date: str) -> None:
        self.root = Path(root)
        self.date = date

    @property
    def raw(self) -> Path:
        return self.root / "raw"

    @property
    def date_dir(self) -> Path:
        return self.raw / self.date

    def drive_name(self, number: int) -> str:
        return f"{self.date}_drive_{number:04d}_sync"

    def drive_dir(self, number: int) -> Path:
        return self.date_dir / self.drive_name(number)

    def raw_image(self, number: int, camera: int, frame: int) -> Path:
        return self.drive_dir(number) / f"image_{camera:02d}" / "data" / f"{frame:010d}.png"

    def raw_scan(self, number: int, frame: int) -> Path:
        return self.drive_dir(number) / "velodyne_points" / "data" / f"{frame:010d}.bin"

    def semantics(self, kind: str, index: int) -> Path:
        return self.root / "data_semantics" / "training" / kind / f"{index:06d}_10.png"

    @property
    def mapping(self) -> Path:
        return self.root / "devkit" / "mapping" / "train_mapping.txt"

    def velodyne_raw(self, split: str, number: int, camera: int, frame: int) -> Path:
        return (self.root / "data_depth_velodyne" / split / self.drive_name(number) / "proj_depth" / "velodyne_raw"
                / f"image_{camera:02d}" / f"{frame:010d}.png")

    def groundtruth(self, split: str, number: int, camera: int, frame: int) -> Path:
        return (self.root / "data_depth_annotated" / split / self.drive_name(number) / "proj_depth" / "groundtruth"
                / f"image_{camera:02d}" / f"{frame:010d}.png")

    def dense_depth(self, number: int, frame: int) -> Path:
        return self.root / "dense_depth" / self.drive_name(number) / "image_02" / f"{frame:010d}.png"


def write_calibration(layout: WorldLayout, rig: SensorRig) -> None:
    """Write the date's three calibration files in the genuine files' layout."""
    write_text(layout.date_dir / CAM_TO_CAM, format_calib(rig.cam_to_cam))
    write_text(layout.date_dir / VELO_TO_CAM, format_calib(rig.velo_to_cam))
    write_text(layout.date_dir / IMU_TO_VELO, format_calib(rig.imu_to_velo))


def format_timestamps(start: datetime, seconds: np.ndarray) -> str:
    """KITTI ``timestamps.txt``: one ``YYYY-MM-DD HH:MM:SS.nnnnnnnnn`` line per frame."""
    lines = []
    for s in seconds:
        ns = int(round(float(s) * 1e9))
        t = start + timedelta(microseconds=ns // 1000)
        lines.append(f"{t:%Y-%m-%d %H:%M:%S}.{t.microsecond:06d}{ns % 1000:03d}")
    return "\n".join(lines) + "\n"


def write_timestamps(layout: WorldLayout, number: int, start: datetime, times: np.ndarray,
                     scan_period: float) -> None:
    """Timestamps of the colour cameras and of the Velodyne (start, middle and end of each sweep)."""
    drive = layout.drive_dir(number)
    for cam in (2, 3):
        write_text(drive / f"image_{cam:02d}" / "timestamps.txt", format_timestamps(start, times))
    velo = drive / "velodyne_points"
    write_text(velo / "timestamps.txt", format_timestamps(start, times))
    write_text(velo / "timestamps_start.txt", format_timestamps(start, times - scan_period / 2))
    write_text(velo / "timestamps_end.txt", format_timestamps(start, times + scan_period / 2))


OXTS_FIELDS = (
    ("lat", "latitude of the oxts-unit (deg)"),
    ("lon", "longitude of the oxts-unit (deg)"),
    ("alt", "altitude of the oxts-unit (m)"),
    ("roll", "roll angle (rad),  0 = level, positive = left side up (-pi..pi)"),
    ("pitch", "pitch angle (rad), 0 = level, positive = front down (-pi/2..pi/2)"),
    ("yaw", "heading (rad),     0 = east,  positive = counter clockwise (-pi..pi)"),
    ("vn", "velocity towards north (m/s)"),
    ("ve", "velocity towards east (m/s)"),
    ("vf", "forward velocity, i.e. parallel to earth-surface (m/s)"),
    ("vl", "leftward velocity, i.e. parallel to earth-surface (m/s)"),
    ("vu", "upward velocity, i.e. perpendicular to earth-surface (m/s)"),
    ("ax", "acceleration in x, i.e. in direction of vehicle front (m/s^2)"),
    ("ay", "acceleration in y, i.e. in direction of vehicle left (m/s^2)"),
    ("az", "acceleration in z, i.e. in direction of vehicle top (m/s^2)"),
    ("af", "forward acceleration (m/s^2)"),
    ("al", "leftward acceleration (m/s^2)"),
    ("au", "upward acceleration (m/s^2)"),
    ("wx", "angular rate around x (rad/s)"),
    ("wy", "angular rate around y (rad/s)"),
    ("wz", "angular rate around z (rad/s)"),
    ("wf", "angular rate around forward axis (rad/s)"),
    ("wl", "angular rate around leftward axis (rad/s)"),
    ("wu", "angular rate around upward axis (rad/s)"),
    ("pos_accuracy", "velocity accuracy (north/east in m)"),
    ("vel_accuracy", "velocity accuracy (north/east in m/s)"),
    ("navstat", "navigation status (see navstat_to_string)"),
    ("numsats", "number of satellites tracked by primary GPS receiver"),
    ("posmode", "position mode of primary GPS receiver (see gps_mode_to_string)"),
    ("velmode", "velocity mode of primary GPS receiver (see gps_mode_to_string)"),
    ("orimode", "orientation mode of primary GPS receiver (see gps_mode_to_string)"),
)
ORIGIN_LAT_LON_ALT = (49.011, 8.4165, 112.0)  # a street of Karlsruhe, where KITTI was recorded
EARTH_RADIUS = 6378137.0


def oxts_line(position: np.ndarray, speed: float) -> str:
    """One oxts record for the car at world ``position`` (x = east, y = north, z = up, metres) driving east
    at ``speed`` m/s on a level road: 30 values, the last five integers, as KITTI's ``oxts/data/*.txt``."""
    lat0, lon0, alt0 = ORIGIN_LAT_LON_ALT
    lat = lat0 + np.degrees(position[1] / EARTH_RADIUS)
    lon = lon0 + np.degrees(position[0] / (EARTH_RADIUS * np.cos(np.radians(lat0))))
    values = [lat, lon, alt0 + position[2], 0.0, 0.0, 0.0, 0.0, speed, speed, 0.0, 0.0,
              0.0, 0.0, 9.81, 0.0, 0.0, 9.81, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.05, 0.02]
    return " ".join(f"{v:.14g}" for v in values) + " 4 10 5 5 6"


def write_oxts(layout: WorldLayout, number: int, start: datetime, times: np.ndarray, positions: np.ndarray,
               speed: float) -> None:
    """The drive's GPS/IMU records: ``[N, 3]`` world positions of the oxts unit, metres."""
    oxts = layout.drive_dir(number) / "oxts"
    write_text(oxts / "dataformat.txt", "".join(f"{name}:   {text}\n" for name, text in OXTS_FIELDS))
    write_text(oxts / "timestamps.txt", format_timestamps(start, times))
    for k, pos in enumerate(positions):
        write_text(oxts / "data" / f"{k:010d}.txt", oxts_line(pos, speed) + "\n")


def write_rgb(path: Path, rgb: np.ndarray) -> Path:
    """Write an ``[H, W, 3] uint8`` RGB image as a colour PNG."""
    return write_png(path, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def write_semantics(layout: WorldLayout, index: int, image_02: Path, label: np.ndarray,
                    instance: np.ndarray) -> None:
    """One ``data_semantics/training`` frame; ``image_2`` is the raw image_02 file, byte for byte."""
    write_bytes(layout.semantics("image_2", index), image_02.read_bytes())
    write_png(layout.semantics("semantic", index), label)
    write_rgb(layout.semantics("semantic_rgb", index), colorize_label_ids(label))
    write_png(layout.semantics("instance", index), instance)


def write_mapping(layout: WorldLayout, lines: list[tuple[int, int] | None]) -> None:
    """``train_mapping.txt``: line i names the raw frame of semantics frame i, or is empty (None)."""
    text = "".join(
        "\n" if ref is None else f"{layout.date} {layout.drive_name(ref[0])} {ref[1]:010d}\n" for ref in lines)
    write_text(layout.mapping, text)


__all__ = ["WorldLayout", "write_calibration", "write_timestamps", "write_oxts", "write_rgb", "write_semantics",
           "write_mapping", "write_depth_png", "write_velodyne_bin"]
