"""Every bench's machine line, its refusal on a loaded machine and the marks of --allow-loaded (bench/_machine.py)."""

from __future__ import annotations

import argparse
import sys

import pytest

from tests.conftest import REPO

sys.path.insert(0, str(REPO / "bench"))
import _machine  # noqa: E402


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    _machine.add_arguments(p)
    return p.parse_args(list(argv))


def test_idle_machine_prints_its_line_and_goes_on(monkeypatch, capsys):
    monkeypatch.setattr(_machine.os, "getloadavg", lambda: (0.5, 0.4, 0.3))
    monkeypatch.setattr(_machine, "cores", lambda: 2)
    _machine.start(_args(), "bench_x")
    line = capsys.readouterr().out.strip()
    assert line.startswith("machine: ") and "2 cores" in line and "CPU capability" in line
    assert "torch threads" in line and "load average 0.50 0.40 0.30" in line


def test_loaded_machine_refuses_in_one_line(monkeypatch, capsys):
    monkeypatch.setattr(_machine.os, "getloadavg", lambda: (2.5, 2.0, 1.0))
    monkeypatch.setattr(_machine, "cores", lambda: 2)
    with pytest.raises(SystemExit) as stop:
        _machine.start(_args(), "bench_x")
    assert stop.value.code == _machine.REFUSED != 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2 and lines[1].startswith("bench_x: refusing to report figures") and "2.50" in lines[1]
    _machine.start(_args(), "bench_y", timed=False)  # accuracies: the load does not matter


def test_allow_loaded_marks_every_line(monkeypatch, capsys):
    monkeypatch.setattr(_machine.os, "getloadavg", lambda: (3.0, 2.0, 1.0))
    monkeypatch.setattr(_machine, "cores", lambda: 2)
    monkeypatch.setattr(sys, "stdout", sys.stdout)  # restored after the test (start replaces it)
    _machine.start(_args("--allow-loaded"), "bench_x")
    print("fast  12.0 ms")
    print("slow", 30.5, "ms", end="")
    print(" (target 40 ms)")
    sys.stdout.flush()
    out = capsys.readouterr().out.splitlines()
    assert out[1].startswith("bench_x: WARNING")
    mark = "  [LOADED: load 3.00 > 2 cores, not a figure to quote]"
    assert out[2:] == [f"fast  12.0 ms{mark}", f"slow 30.5 ms (target 40 ms){mark}"]
