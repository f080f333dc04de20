"""depth --shard K/N: a deterministic partition; N shards (one after another or at the same time) fill a folder
exactly as one run does; a shard never replaces a folder's settings."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from depthseg.cli import main
from depthseg.depth.generate import prepare_folder
from depthseg.depth.registry import build_source
from depthseg.errors import DepthsegError

from .conftest import REPO
from .synth_fixtures import tiny_world  # noqa: F401


@pytest.fixture(scope="module")
def dataset(tiny_world, tmp_path_factory):  # noqa: F811
    out = tmp_path_factory.mktemp("shard") / "dc"
    assert main(["import-dc", "--velodyne", str(tiny_world / "data_depth_velodyne"), "--annotated",
                 str(tiny_world / "data_depth_annotated"), "--raw", str(tiny_world / "raw"), "--out", str(out)]) == 0
    return out


def _files(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_shards_fill_the_folder_as_one_run_does(dataset, tmp_path, capsys):
    one, sharded = tmp_path / "one", tmp_path / "sharded"
    shutil.copytree(dataset, one, symlinks=True)
    shutil.copytree(dataset, sharded, symlinks=True)
    assert main(["depth", "--data", str(one), "--source", "ipbasic"]) == 0
    for k in (3, 1, 2):
        assert main(["depth", "--data", str(sharded), "--source", "ipbasic", "--shard", f"{k}/3"]) == 0
    printed = capsys.readouterr().out
    assert "depth ipbasic (shard 1/3: 2 of 4 frames): 2 written" in printed
    assert "(shard 3/3: 1 of 4 frames)" in printed
    a, b = _files(one / "depth" / "ipbasic"), _files(sharded / "depth" / "ipbasic")
    assert a.keys() == b.keys() and len(a) == 5 and a == b


def test_concurrent_shards_on_a_new_folder(dataset, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(dataset, data, symlinks=True)
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    procs = [subprocess.Popen([sys.executable, "-m", "depthseg", "depth", "--data", str(data), "--source", "ipbasic",
                               "--shard", f"{k}/3"], cwd=REPO, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for k in (1, 2, 3)]
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    folder = data / "depth" / "ipbasic"
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        [f"{i}.png" for i in (data / "splits" / "train.txt").read_text().split()]
        + [f"{i}.png" for i in (data / "splits" / "val.txt").read_text().split()] + ["source.json"])
    assert json.loads((folder / "source.json").read_text())["kind"] == "ipbasic"


def test_a_shard_never_replaces_other_settings_or_unknown_maps(dataset, tmp_path, capsys):
    data = tmp_path / "data"
    shutil.copytree(dataset, data, symlinks=True)
    assert main(["depth", "--data", str(data), "--source", "ipbasic", "--shard", "1/2"]) == 0
    folder = data / "depth" / "ipbasic"
    record = json.loads((folder / "source.json").read_text())
    record["method"] = "multiscale"
    (folder / "source.json").write_text(json.dumps(record))
    before = _files(folder)
    assert main(["depth", "--data", str(data), "--source", "ipbasic", "--shard", "2/2", "--overwrite"]) == 2
    assert "--shard never replaces them" in capsys.readouterr().err
    assert _files(folder) == before
    (folder / "source.json").unlink()
    assert main(["depth", "--data", str(data), "--source", "ipbasic", "--shard", "2/2", "--overwrite"]) == 2
    assert "no source.json, so their settings are unknown (use --overwrite in a run without --shard" in \
        capsys.readouterr().err
    # the same source without --shard and with --overwrite may replace them
    assert main(["depth", "--data", str(data), "--source", "ipbasic", "--overwrite"]) == 0


def test_a_new_record_is_created_once(tmp_path):
    source = build_source("ipbasic")
    folder = tmp_path / "depth" / "ipbasic"
    prepare_folder(folder, source, overwrite=False, sharded=True)
    first = (folder / "source.json").stat().st_ino
    prepare_folder(folder, source, overwrite=False, sharded=True)  # a second shard finds it and checks it
    assert (folder / "source.json").stat().st_ino == first
    with pytest.raises(DepthsegError, match="--shard never replaces"):
        prepare_folder(folder, build_source("ipbasic:method=multiscale"), overwrite=True, sharded=True)
    assert not list(folder.glob(".source.json.*"))


def test_bad_shards_and_workers_are_refused(dataset, capsys):
    for bad in ("0/2", "3/2", "x"):
        assert main(["depth", "--data", str(dataset), "--source", "ipbasic", "--shard", bad]) == 2
        assert "--shard" in capsys.readouterr().err
    assert main(["depth", "--data", str(dataset), "--source", "ipbasic", "--workers", "0"]) == 2
    assert "--workers 0: must be at least 1" in capsys.readouterr().err
