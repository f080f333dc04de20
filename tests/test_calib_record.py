"""DatasetLayout.read_calib: the typed, read-only FrameCalib record of calib/<id>.json."""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest

from depthseg.data.calib import FrameCalib, FrameSource
from depthseg.data.layout import DatasetLayout
from depthseg.errors import DepthsegError
from depthseg.io import read_raw_calib


def _write(layout: DatasetLayout, fid: str, record) -> None:
    layout.calib(fid).parent.mkdir(parents=True, exist_ok=True)
    layout.calib(fid).write_text(json.dumps(record))


def test_a_match_raw_record_reads_back_typed_and_frozen(samples, tmp_path):
    cam = read_raw_calib(samples / "raw" / "2011_09_26")
    src = FrameSource("2011_09_26", "2011_09_26_drive_0001_sync", "0000000005", {"calib_dir": "x"})
    layout = DatasetLayout(tmp_path)
    _write(layout, "f", FrameCalib.from_camera(cam, (1242, 375), src).to_dict())
    c = layout.read_calib("f")
    assert isinstance(c, FrameCalib) and c.image_size == (1242, 375) and c.shape == (375, 1242)
    np.testing.assert_allclose(c.K, cam.K)
    np.testing.assert_allclose(c.P2, cam.P2)
    np.testing.assert_allclose(c.P3, cam.P3)
    assert c.velo_to_cam.shape == (4, 4) and c.R_rect.shape == (3, 3)
    assert c.focal == pytest.approx(721.5377) and c.baseline == pytest.approx(0.5327, abs=1e-4)
    assert (c.source.date, c.source.drive, c.source.frame) == ("2011_09_26", "2011_09_26_drive_0001_sync",
                                                               "0000000005")
    assert c.source.details["calib_dir"] == "x" and c.path == str(layout.calib("f"))
    with pytest.raises(ValueError):
        c.K[0, 0] = 1.0  # read-only
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.baseline = 1.0
    assert c["baseline"] == c.baseline and c["image_size"] == [1242, 375]  # code written against the dict


def test_crop_moves_the_principal_point_as_kitti_does(samples):
    c = FrameCalib.from_camera(read_raw_calib(samples / "raw" / "2011_09_26"), (1242, 375))
    crop = c.crop((1242 - 1216) // 2, 375 - 352, 1216, 352)
    assert crop.image_size == (1216, 352)
    assert crop.K[0, 2] == pytest.approx(c.K[0, 2] - 13) and crop.K[1, 2] == pytest.approx(c.K[1, 2] - 23)
    shift = np.array([[1, 0, -13], [0, 1, -23], [0, 0, 1]])
    np.testing.assert_allclose(crop.P3, shift @ c.P3)  # the projection into the cropped image
    assert crop.baseline == c.baseline
    with pytest.raises(ValueError, match="not inside"):
        c.crop(100, 0, 1216, 352)


def test_a_minimal_record_is_enough_and_bad_ones_name_the_file_and_key(tmp_path):
    layout = DatasetLayout(tmp_path)
    _write(layout, "min", {"K": [[90, 0, 80], [0, 90, 24], [0, 0, 1]], "baseline": 0.54, "image_size": [160, 48]})
    c = layout.read_calib("min")
    assert c.P2 is None and c.source is None and c.image_size == (160, 48)
    _write(layout, "floats", {"K": [[90, 0, 80], [0, 90, 24], [0, 0, 1]], "baseline": 0.54, "image_size": [160.0, 48]})
    assert layout.read_calib("floats").image_size == (160, 48)
    good = {"K": [[90, 0, 80], [0, 90, 24], [0, 0, 1]], "baseline": 0.54, "image_size": [160, 48]}
    cases = {
        "nok": ({k: v for k, v in good.items() if k != "K"}, "calibration needs 'K'"),
        "short": (good | {"K": [1, 2, 3]}, "'K' must be 3x3 finite numbers"),
        "base": (good | {"baseline": "wide"}, "'baseline' is not a number"),
        "neg": (good | {"baseline": -0.5}, "is not a positive length"),
        "size": (good | {"image_size": [160.5, 48]}, "'image_size' must be [width, height] in whole pixels"),
        "p2": (good | {"P2": [[1, 2], [3, 4]]}, "'P2' must be 3x4 finite numbers"),
        "list": ([1, 2], "not a JSON object"),
    }
    for fid, (record, message) in cases.items():
        _write(layout, fid, record)
        with pytest.raises(DepthsegError, match=re.escape(message)) as e:
            layout.read_calib(fid)
        assert str(e.value).startswith(str(layout.calib(fid)))
    layout.calib("bad").write_text("{not json")
    with pytest.raises(DepthsegError, match="not valid JSON"):
        layout.read_calib("bad")
    with pytest.raises(DepthsegError, match="calibration not found"):
        layout.read_calib("missing")


def test_the_depth_readers_use_the_record(tmp_path):
    """load_frame and evaluate's frame_calib read through read_calib: a bad baseline is the record's error."""
    from depthseg.depth.evaluate import frame_calib
    from depthseg.depth.frame import load_frame

    layout = DatasetLayout(tmp_path)
    _write(layout, "f", {"K": [[90, 0, 80], [0, 90, 24], [0, 0, 1]], "baseline": 0, "image_size": [160, 48]})
    for call in (lambda: load_frame(layout, "f"), lambda: frame_calib(layout, "f")):
        with pytest.raises(DepthsegError, match="'baseline' 0.0 is not a positive length"):
            call()
