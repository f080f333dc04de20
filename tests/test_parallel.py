"""The one process pool of match-raw, import-dc and depth: spawn, OpenCV single-threaded in each worker."""

from __future__ import annotations

import multiprocessing

import cv2
import pytest

import depthseg.data.cityscapes as cityscapes
import depthseg.data.import_dc as import_dc
import depthseg.data.importer as importer
import depthseg.data.match_raw as match_raw
import depthseg.depth.generate as generate
from depthseg.errors import DepthsegError
from depthseg.parallel import START_METHOD, check_workers, process_map


def probe(x: int) -> tuple[int, str, int]:
    return x * x, multiprocessing.get_start_method(), cv2.getNumThreads()


def test_workers_spawn_with_opencv_single_threaded_and_keep_the_order():
    results = list(process_map(probe, list(range(6)), workers=2))
    assert [r[0] for r in results] == [x * x for x in range(6)]
    assert {r[1] for r in results} == {"spawn"} and {r[2] for r in results} == {1}
    assert list(process_map(probe, [3], workers=1))[0][0] == 9  # in this process, no pool


def test_every_tool_uses_the_one_pool():
    assert START_METHOD == "spawn"
    for module in (importer, generate):
        assert module.process_map is process_map, module.__name__
    for module in (match_raw, import_dc, cityscapes):  # the importers map their frames through the skeleton
        assert module.Import is importer.Import, module.__name__


def test_workers_below_one_are_refused():
    for bad in (0, -1):
        with pytest.raises(DepthsegError, match=f"--workers {bad}: must be at least 1"):
            check_workers(bad)
        with pytest.raises(DepthsegError):
            list(process_map(probe, [1], workers=bad))


def test_depth_refuses_workers_0_as_match_raw_does(tmp_path, capsys):
    from depthseg.cli import main

    from .test_depth_cli import _dataset

    layout, _ = _dataset(tmp_path)
    assert main(["depth", "--data", str(layout.root), "--source", "ipbasic", "--workers", "0"]) == 2
    assert capsys.readouterr().err.strip() == "depthseg depth: error: --workers 0: must be at least 1"
    assert not (layout.root / "depth").exists()
